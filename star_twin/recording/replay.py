"""Replay a run recording (.rrd) in the rerun viewer, or say how to view it.

With a display (``DISPLAY`` or ``WAYLAND_DISPLAY`` set) the native viewer from
the same environment as this Python (``<venv>/bin/rerun``) is started on the
file and :func:`replay` returns its exit code.  Without one, a few lines say
how to view the file elsewhere (``star-twin replay --web``, or the native viewer
on another machine) and it returns 0; no server is started. With ``web=True``
:func:`replay` serves the file in rerun's web viewer on 127.0.0.1 only
(:mod:`star_twin.recording.webview`), prints the URL and serves until Ctrl-C or
SIGTERM, which stop the viewer it started.

No telemetry: rerun's viewer sends usage analytics unless its analytics config
says otherwise (``rerun analytics disable`` writes ``rerun/analytics.json`` in the
user's config folder). Every viewer this module starts runs with
:func:`viewer_env`: ``XDG_CONFIG_HOME`` points at a star-twin folder whose
``rerun/analytics.json`` has analytics disabled, written by rerun's own
``rerun analytics disable``. The user's own rerun configuration is not touched.
"""
from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import rerun as rr

from star_twin.core.errors import InputError
from star_twin.recording.reader import complete_prefix_length, read_back


def _has_display() -> bool:
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def viewer_executable() -> str | None:
    """The ``rerun`` executable next to this Python, else the one on PATH, else None."""
    exe = Path(sys.executable).with_name("rerun")
    if exe.is_file() and os.access(exe, os.X_OK):
        return str(exe)
    return shutil.which("rerun")


def analytics_config_home() -> Path:
    """The config folder star-twin gives the rerun viewer (``XDG_CONFIG_HOME``).

    ``$XDG_CACHE_HOME/star-twin/rerun-config`` (``~/.cache/...`` by default), or
    ``$STAR_TWIN_RERUN_CONFIG`` when set.
    """
    env = os.environ.get("STAR_TWIN_RERUN_CONFIG")
    if env:
        return Path(env)
    cache = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(cache) / "star-twin" / "rerun-config"


def viewer_env(exe: str | None = None) -> dict[str, str]:
    """The environment for a rerun viewer or CLI started by star-twin: analytics off.

    Parameters
    ----------
    exe : str, optional
        The ``rerun`` executable (default :func:`viewer_executable`).

    Returns
    -------
    dict of str to str
        ``os.environ`` with ``XDG_CONFIG_HOME`` set to :func:`analytics_config_home`,
        in which ``rerun analytics disable`` has been run once.

    Raises
    ------
    star_twin.core.errors.InputError
        No ``rerun`` executable, or it could not write its analytics config.
    """
    exe = exe or viewer_executable()
    if exe is None:
        raise InputError(f"no 'rerun' executable found; pip install rerun-sdk=={rr.__version__}")
    home = analytics_config_home()
    env = dict(os.environ, XDG_CONFIG_HOME=str(home))
    if not (home / "rerun" / "analytics.json").is_file():
        try:
            home.mkdir(parents=True, exist_ok=True)
            done = subprocess.run([exe, "analytics", "disable"], env=env, capture_output=True,
                                  timeout=30, check=False)
        except (OSError, subprocess.TimeoutExpired) as e:
            raise InputError(f"{home}: cannot turn rerun's analytics off there ({e})") from None
        if done.returncode != 0 or not (home / "rerun" / "analytics.json").is_file():
            raise InputError(f"{home}: 'rerun analytics disable' failed (exit {done.returncode})")
    return env


def validate(path) -> tuple[Path, dict[str, int]]:
    """Check that ``path`` is an existing ``.rrd`` that rerun can read.

    Parameters
    ----------
    path : str or Path
        A ``.rrd`` file, or a run folder (its ``run.rrd``).

    Returns
    -------
    tuple of (Path, dict of str to int)
        The resolved path and its rows per entity on ``sim_time``
        (:func:`star_twin.recording.recorder.read_back`).

    Raises
    ------
    star_twin.core.errors.InputError
        Missing file, wrong extension, or not a readable rerun recording.
    """
    p = Path(path).expanduser()
    if p.is_dir():                       # a run folder: its run.rrd
        if not (p / "run.rrd").is_file():
            raise InputError(f"{p}: is a folder with no run.rrd in it; expected a .rrd file "
                             "or a run folder that holds one")
        p = p / "run.rrd"
    if not p.is_file():
        raise InputError(f"{p}: recording not found")
    if p.suffix.lower() != ".rrd":
        raise InputError(f"{p}: not a rerun recording (expected a .rrd file)")
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)   # truncation is reported below
        counts = read_back(p)
    return p.resolve(), counts


def serve_web(p: Path, port: int, truncated: bool = False) -> int:
    """Serve ``p`` in rerun's web viewer on 127.0.0.1, print its URL, serve until stopped.

    Ctrl-C or SIGTERM stop the viewer and the file server and return 0; the viewer
    exiting by itself returns its exit code.

    Raises
    ------
    star_twin.core.errors.InputError
        No ``rerun`` executable, a port in use, or the viewer did not come up.
    """
    from star_twin.recording.webview import HOST, WebViewer

    exe = viewer_executable()
    if exe is None:
        raise InputError(f"{p}: no 'rerun' executable found; pip install rerun-sdk=={rr.__version__}")
    env = viewer_env(exe)

    def on_term(signum, frame):
        raise KeyboardInterrupt

    # both, whatever this process inherited (a shell's background job ignores SIGINT)
    old = {s: signal.signal(s, on_term) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        with WebViewer(p, exe, env, port) as viewer:
            if truncated:
                print(f"note: {p.name} ends in a partly written message (run killed?); "
                      "the viewer may show only its first part", file=sys.stderr)
            print(f"serving {p.name} in rerun's web viewer on {HOST} only (analytics off)\n"
                  f"open: {viewer.url}\n"
                  f"from another machine: ssh -L {viewer.port}:{HOST}:{viewer.port} "
                  f"-L {viewer.port + 1}:{HOST}:{viewer.port + 1} THIS_HOST, then open the URL there\n"
                  "Ctrl-C stops it", flush=True)
            try:
                return viewer.wait()
            except KeyboardInterrupt:
                print("stopped the web viewer", file=sys.stderr)
                return 0
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def replay(path, *, web: bool = False, port: int | None = None) -> int:
    """Open a recording in the rerun viewer, or print how to view it.

    Parameters
    ----------
    path : str or Path
        A ``.rrd`` file written by :class:`star_twin.recording.recorder.RunRecorder`.
    web : bool
        Serve it in rerun's web viewer on 127.0.0.1 instead (:func:`serve_web`),
        display or not.
    port : int, optional
        The web viewer page's port (default 9090; the file goes on port + 1;
        0 picks two free ports).

    Returns
    -------
    int
        The viewer's exit code with a display; 0 without one (after printing
        one line per way to view the file).

    Raises
    ------
    star_twin.core.errors.InputError
        Missing file, wrong extension, not a readable rerun recording, or no
        ``rerun`` viewer executable found while a display is available.
    """
    p, counts = validate(path)
    n_prefix = complete_prefix_length(p)
    truncated = n_prefix is not None and n_prefix < p.stat().st_size
    if web:
        from star_twin.recording.webview import DEFAULT_PORT

        return serve_web(p, DEFAULT_PORT if port is None else port, truncated)
    if _has_display():
        exe = viewer_executable()
        if exe is None:
            raise InputError(f"{p}: no 'rerun' viewer executable found; pip install rerun-sdk=={rr.__version__}")
        if truncated:
            print(f"note: {p.name} ends in a partly written message (run killed?); "
                  "the viewer may show only its first part", file=sys.stderr)
        from star_twin.recording import procgroup

        # in a group of its own, so that Ctrl-C or SIGTERM here stop the wrapper's viewer too
        return procgroup.run([exe, str(p)], env=viewer_env(exe))
    rows = sum(counts.values())
    lines = [
        f"no display (DISPLAY and WAYLAND_DISPLAY unset): not starting the viewer for {p.name}",
        f"recording: {p} ({len(counts)} entities, {rows} rows on sim_time"
        + (", truncated: run was killed while writing" if truncated else "") + ")",
        f"serve it in the web viewer from here (127.0.0.1 only, analytics off): "
        f"star-twin replay --web {p}  and open the URL it prints "
        "(from another machine, forward its two ports over ssh)",
        f"or on a machine with a display: rerun {p}",
        "rerun's viewer sends usage analytics unless told not to: run 'rerun analytics disable' "
        "once there first",
        f"viewer install there (same version as the recorder): pip install rerun-sdk=={rr.__version__}",
    ]
    print("\n".join(lines))
    return 0
