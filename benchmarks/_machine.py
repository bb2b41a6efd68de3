"""What machine a benchmark ran on (imported by the scripts in this folder)."""

from __future__ import annotations

import platform
from pathlib import Path


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo``; ``platform.processor()`` elsewhere)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


#: why the probe is there: this project's dev machine (2 vCPUs of a shared host) ran the same
#: MuJoCo generation at 23 CPU ms per sample in one hour and 49 in the next, idle both times
SPEED_PROBE_NOTE = (
    "CPU ms of fixed work (min of 5): 'python' 10^6 interpreted additions, 'opencv' 20 float32 "
    "640x480 box filters + a 10^6 float32 sort; compare absolute figures only between runs "
    "whose probes agree"
)


def speed_probe(repeats: int = 5) -> dict[str, float]:
    """CPU ms of two fixed workloads (the minimum of ``repeats``): a pure-Python loop and
    float32 OpenCV/numpy work. A benchmark records it before and after its runs, so a slow
    period of a shared machine (other virtual machines on the same host) can be told apart
    from a slow change: absolute times compare only between runs whose probes agree."""
    import time

    import cv2
    import numpy as np

    img = np.random.default_rng(0).random((480, 640), dtype=np.float32)
    vec = np.random.default_rng(1).random(10**6, dtype=np.float32)

    def py() -> None:
        s = 0
        for i in range(10**6):
            s += i

    def ocv() -> None:
        for _ in range(20):
            cv2.boxFilter(img, -1, (9, 9))
        np.sort(vec)

    out = {}
    for name, fn in (("python", py), ("opencv", ocv)):
        fn()  # discarded: a process's first passes read 10-80 % slow (review), later ones agree
        fn()
        best = float("inf")
        for _ in range(repeats):
            t = time.process_time()
            fn()
            best = min(best, time.process_time() - t)
        out[f"{name}_cpu_ms"] = round(best * 1e3, 2)
    return out
