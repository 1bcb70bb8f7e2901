"""``star-twin replay --web``: the real rerun web viewer serves a recording on 127.0.0.1 only.

No browser: the page and the recording are fetched over HTTP, the blueprint is read back
from the file with rerun's own reader, and a signal stops every process it started.
"""
from __future__ import annotations

import os
import re
import signal
import socket
import subprocess
import sys
import time
import urllib.parse
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from star_twin.recording.reader import blueprint_views, read_back
from star_twin.recording.recorder import RunRecorder
from star_twin.recording.replay import viewer_executable
from star_twin.recording.webview import HOST, free_port_pair


def _viewer_binary() -> str | None:
    """The rerun binary itself (``<venv>/bin/rerun`` is a wrapper around it), if installed."""
    try:
        import rerun_cli
    except ImportError:
        return None
    exe = Path(rerun_cli.__file__).with_name("rerun")
    return str(exe) if exe.is_file() and os.access(exe, os.X_OK) else None


pytestmark = pytest.mark.skipif(viewer_executable() is None or _viewer_binary() is None,
                                reason="no rerun viewer binary in this environment (rerun-sdk's rerun_cli)")


@pytest.fixture(scope="module")
def rrd(tmp_path_factory):
    path = tmp_path_factory.mktemp("web") / "run.rrd"
    corners = {k: np.array([[2, y, -1.9], [2, y - .15, -1.9], [2, y - .15, -2.05], [2, y, -2.05]], float)
               for k, y in (("L", .375), ("C", .075), ("R", -.225))}
    img = np.zeros((480, 640), np.uint8)
    img[200:280, 100:180] = 230
    with RunRecorder(path, target_corners_world=corners, vehicle_position_world=[0.5, 0.45, -2.45]) as rec:
        for k in range(5):
            rec.log_camera(0.1 * k, img, np.zeros((2, 2)), np.array([True, False]))
            rec.log_state(0.1 * k, np.zeros(6), np.full(6, 1e-3), np.zeros(6), np.zeros(8), np.zeros(8), True)
    return path


def _viewer_pids(port: int) -> list[int]:
    """Processes whose command line serves the web viewer on ``port`` (this test's only)."""
    out = subprocess.run(["ps", "-ww", "-eo", "pid=,args="], capture_output=True, text=True, check=True).stdout
    return [int(line.split()[0]) for line in out.splitlines()
            if "--serve-web" in line and f"--web-viewer-port {port}" in line]


def test_serves_page_and_recording_on_loopback_and_stops_on_signal(rrd, tmp_path):
    port = free_port_pair()
    env = dict(os.environ, STAR_TWIN_RERUN_CONFIG=str(tmp_path / "cfg"), PYTHONUNBUFFERED="1")
    env.pop("DISPLAY", None)
    proc = subprocess.Popen([sys.executable, "-m", "star_twin.cli", "replay", "--web", "--port", str(port),
                             str(rrd)], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        url = None
        deadline = time.monotonic() + 90
        while url is None and time.monotonic() < deadline:
            line = proc.stdout.readline()
            if not line:
                break
            m = re.match(r"open: (\S+)", line)
            url = m.group(1) if m else None
        assert url, f"no URL printed; stderr: {proc.stderr.read() if proc.poll() is not None else ''}"
        page = urllib.parse.urlsplit(url)
        assert (page.hostname, page.port) == (HOST, port)
        file_url = urllib.parse.parse_qs(page.query)["url"][0]
        assert urllib.parse.urlsplit(file_url).hostname == HOST

        with urllib.request.urlopen(url, timeout=30) as r:                   # the viewer's page
            html = r.read().decode(errors="replace")
        assert r.status == 200 and "<html" in html.lower() and "rerun" in html.lower()
        with urllib.request.urlopen(f"http://{HOST}:{port}/re_viewer_bg.wasm", timeout=60) as r:
            assert r.read(4) == b"\x00asm"                                    # the viewer itself
        with urllib.request.urlopen(file_url, timeout=30) as r:               # the recording
            assert r.headers["Access-Control-Allow-Origin"] == f"http://{HOST}:{port}"
            assert r.read() == rrd.read_bytes()
        with pytest.raises(urllib.error.HTTPError, match="404"):
            urllib.request.urlopen(file_url.rsplit("/", 1)[0] + "/etc/passwd", timeout=10)
        # nothing listens on this machine's other addresses
        others = {a[4][0] for a in socket.getaddrinfo(socket.gethostname(), None, socket.AF_INET)} - {HOST}
        for addr in sorted(a for a in others if not a.startswith("127.")):
            for p in (port, port + 1):
                with socket.socket() as s:
                    s.settimeout(2)
                    assert s.connect_ex((addr, p)) != 0, f"{addr}:{p} answers"
        assert proc.poll() is None and _viewer_pids(port), f"the web viewer is not running ({proc.poll()})"
    finally:
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGTERM)
        rc = proc.wait(timeout=30)
    assert rc == 0, proc.stderr.read()
    assert "stopped the web viewer" in proc.stderr.read()
    time.sleep(0.2)
    assert _viewer_pids(port) == []                  # neither the wrapper nor the binary is left
    for p in (port, port + 1):                       # nothing listens any more
        with socket.socket() as s:
            s.settimeout(2)
            assert s.connect_ex((HOST, p)) != 0, f"{HOST}:{p} still answers"


def test_blueprint_in_the_served_file(rrd):
    views = {v["name"]: v for v in blueprint_views(rrd)}
    assert views["Camera"]["kind"] == "2D" and views["World"]["kind"] == "3D"
    assert views["Events"]["kind"] == "TextLog"
    units = {"x (mm)", "y (mm)", "z (mm)", "roll (mrad)", "pitch (mrad)", "yaw (mrad)",
             "Thrust T1-T4 (N)", "Thrust T5-T8 (N)", "Speed T1-T4 (rev/min)", "Speed T5-T8 (rev/min)"}
    assert units <= set(views)
    entities = read_back(rrd)
    for name, v in views.items():
        if v["kind"] != "TimeSeries":
            continue
        shown = _matching(v, entities) | _matching(v, read_back(rrd, static=True))
        assert 1 <= len(shown) <= 4, (name, shown)           # a legend of four rows at most


def _matching(view: dict, entities) -> set[str]:
    """The entities (no leading /) a view's origin and content queries select."""
    origin = view["origin"].strip("/")
    out = set()
    for q in view["contents"]:
        q = q.lstrip("+ ").replace("$origin", "/" + origin).strip("/")
        for e in entities:
            if (q.endswith("/**") and (e == q[:-3] or e.startswith(q[:-3] + "/"))) or e == q:
                if e.startswith("plot/") or e.startswith("thrusters/") or e.startswith("status/"):
                    out.add(e)
    return out


def test_port_in_use_is_one_line_exit_2(rrd, tmp_path):
    with socket.socket() as busy:
        busy.bind((HOST, 0))
        busy.listen()
        port = busy.getsockname()[1]
        env = dict(os.environ, STAR_TWIN_RERUN_CONFIG=str(tmp_path / "cfg"))
        done = subprocess.run([sys.executable, "-m", "star_twin.cli", "replay", "--web", "--port", str(port),
                               str(rrd)], env=env, capture_output=True, text=True, timeout=60)
    assert done.returncode == 2, done.stderr
    assert done.stderr.count("\n") == 1 and "in use" in done.stderr and "Traceback" not in done.stderr


@pytest.mark.parametrize("bad", ["80", "x"])
def test_bad_port_is_exit_2(rrd, bad):
    done = subprocess.run([sys.executable, "-m", "star_twin.cli", "replay", "--web", "--port", bad, str(rrd)],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 2 and done.stderr.count("\n") == 1 and "--port" in done.stderr
