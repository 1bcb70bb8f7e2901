"""What the benchmarks share: the machine line and the marked sections of docs/performance.md."""
from __future__ import annotations

import os
import platform
from pathlib import Path

import cv2
import numpy as np

REPO = Path(__file__).resolve().parent.parent
DOC = REPO / "docs" / "performance.md"
DOC_INTRO = """# Performance

Measured figures for star-twin, each section written by the benchmark named in it
(rerun the benchmark to refresh its section; do not edit between the markers by hand).
"""


def machine() -> str:
    """CPU, cores, library versions and the load average now (the machine is shared)."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        load = f"; load average {os.getloadavg()[0]:.2f} at start (shared machine)"
    except OSError:
        load = ""
    return (f"{cpu}, {os.cpu_count()} cores, no GPU; Python {platform.python_version()}, "
            f"numpy {np.__version__}, OpenCV {cv2.__version__} (default {cv2.getNumThreads()} "
            f"threads){load}")


def write_section(name: str, text: str, path: Path = DOC) -> None:
    """Replace (or add) only the section between ``<!-- name -->`` and ``<!-- /name -->``."""
    begin, end = f"<!-- {name} -->", f"<!-- /{name} -->"
    block = f"{begin}\n{text}\n{end}"
    if path.exists():
        doc = path.read_text()
        if begin in doc and end in doc:
            head, rest = doc.split(begin, 1)
            _, tail = rest.split(end, 1)
            doc = head + block + tail
        else:
            doc = doc.rstrip("\n") + "\n\n" + block + "\n"
    else:
        path.parent.mkdir(parents=True, exist_ok=True)
        doc = DOC_INTRO + "\n" + block + "\n"
    path.write_text(doc)
