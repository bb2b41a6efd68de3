"""Benchmark: how soon the viewer has drawn a 640 x 480 frame with 20 candidates in a browser.

    python benchmarks/bench_viewer.py [--out benchmarks/results/viewer.json] [--loads 3]

Debian's Chromium, headless, software WebGL (SwiftShader), driven by playwright
(gentlegrasp._viewer.browser). The run folder is synthetic (gentlegrasp._viewer.synthetic:
a bin with three items, 20 grippers; by default the viewer draws every 2nd pixel of a
640 x 480 frame, 76 800 points, ``MAX_DISPLAY_POINTS``; ``--every-pixel`` draws all 307 200). For each of ``--loads``
page loads: ``t_load`` = the page's load event (Navigation Timing, from the start of
navigation). A script injected before the page's own (``PROBE``) keeps the WebGL drawing
buffer and samples the canvas (64 x 48 points) every 100 ms; once it has not changed for 3 s
the last sample is the *final* frame, and ``t_drawn`` is the first sample that already equals
it (under 0.5 % of the sample points differing by more than 40 in the channel sum).
Target (issue 12): ``t_drawn - t_load`` <= 2 s. Viewport 1024 x 768. The JSON also records
when the viewer's websocket connected (its console message) and the machine's load average:
software WebGL shares the CPU, so a busy machine slows every frame. Prints and writes JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
from _machine import cpu_model

from gentlegrasp._viewer.browser import Browser, find_chromium
from gentlegrasp._viewer.synthetic import write_synthetic_run
from gentlegrasp.io import atomic_write_text
from gentlegrasp.viewer import serve

TARGET_S = 2.0


#: Injected before the page's scripts: WebGL contexts keep their drawing buffer, and every
#: 100 ms a 64 x 48 sample of the canvas is logged with ``performance.now()`` (ms since the
#: navigation started).
PROBE = """
(() => {
  const orig = HTMLCanvasElement.prototype.getContext;
  HTMLCanvasElement.prototype.getContext = function (type, attrs) {
    const gl = type === "webgl2" || type === "webgl";
    const ctx = orig.call(this, type, gl ? Object.assign({}, attrs || {}, {preserveDrawingBuffer: true}) : attrs);
    if (gl && ctx && this.width > 8) window.__ggGL = ctx;
    return ctx;
  };
  window.__ggLog = [];
  setInterval(() => {
    const gl = window.__ggGL;
    if (!gl) return;
    const w = gl.drawingBufferWidth, h = gl.drawingBufferHeight;
    if (w < 64 || h < 48) return;
    const buf = new Uint8Array(w * h * 4);
    gl.readPixels(0, 0, w, h, gl.RGBA, gl.UNSIGNED_BYTE, buf);
    const sig = [];
    for (let j = 0; j < 48; j++) for (let i = 0; i < 64; i++) {
      const k = 4 * (Math.floor((j + 0.5) * h / 48) * w + Math.floor((i + 0.5) * w / 64));
      sig.push(buf[k], buf[k + 1], buf[k + 2]);
    }
    window.__ggLog.push([performance.now(), sig]);
  }, 100);
})();
"""


#: The samples of the last ``ms`` milliseconds, or [] while the log is shorter than that.
RECENT = """(ms) => {
  const L = window.__ggLog;
  if (!L.length || L[L.length - 1][0] - L[0][0] < ms) return [];
  const t = L[L.length - 1][0];
  return L.filter((x) => x[0] >= t - ms);
}"""


def _tree_cpu_s(root: int) -> float:
    """CPU seconds (user + system) used so far by process ``root`` and its descendants
    (Linux /proc; 0 where unreadable). Chromium's renderer and GPU (SwiftShader) processes are
    children of its browser process."""
    tick = os.sysconf("SC_CLK_TCK")
    parent, cpu = {}, {}
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            with open(f"/proc/{d}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
        except OSError:
            continue
        parent[int(d)] = int(fields[1])
        cpu[int(d)] = (int(fields[11]) + int(fields[12])) / tick
    total, todo = 0.0, [root]
    while todo:
        p = todo.pop()
        total += cpu.get(p, 0.0)
        todo.extend(c for c, pp in parent.items() if pp == p)
    return total


class CpuSampler:
    """Samples :func:`_tree_cpu_s` of the browser every 50 ms in a thread: ``at(t)`` is the CPU
    time used between :meth:`start` and ``t`` seconds after it (linear between samples)."""

    def __init__(self, root: int) -> None:
        self.root, self.samples = root, []
        self._stop = threading.Event()

    def start(self) -> None:
        self.t0, self.c0 = time.perf_counter(), _tree_cpu_s(self.root)
        self.samples = [(0.0, 0.0)]
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(0.05):
            self.samples.append((time.perf_counter() - self.t0, _tree_cpu_s(self.root) - self.c0))

    def stop(self) -> None:
        self._stop.set()
        self._thread.join()

    def at(self, t: float) -> float:
        ts, cs = zip(*self.samples, strict=True)
        return float(np.interp(t, ts, cs))


def browser_pid(profile: str) -> int:
    """Pid of the Chromium browser process started with ``--user-data-dir=profile``."""
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/cmdline", "rb") as f:
                    cmd = f.read().split(b"\0")
            except OSError:
                continue
            if any(a == f"--user-data-dir={profile}".encode() for a in cmd) and not any(
                a.startswith(b"--type=") for a in cmd
            ):
                return int(d)
    raise RuntimeError(f"no Chromium process with --user-data-dir={profile}")


def _diff(a: np.ndarray, b: np.ndarray) -> float:
    return float((np.abs(a.astype(int) - b.astype(int)).sum(axis=-1) > 40).mean())


def one_load(
    page, url: str, cpu: CpuSampler | None = None, *, settle_s: float = 25.0, quiet_s: float = 3.0
) -> dict[str, float]:
    """Times (s, from the start of navigation) of one page load; see the module docstring.
    With ``cpu``: also the browser's CPU seconds from the navigation to the drawn frame."""
    page.goto("about:blank")
    if cpu is not None:
        cpu.start()
    page.goto(url, wait_until="load")
    t_load = page.evaluate("performance.getEntriesByType('navigation')[0].loadEventEnd") / 1000
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < settle_s:  # until the canvas has not changed for quiet_s
        time.sleep(0.5)
        recent = page.evaluate(RECENT, quiet_s * 1000)
        if recent:
            sig = [np.array(x[1]).reshape(-1, 3) for x in recent]
            if sig[-1].std() > 5 and all(_diff(s, sig[-1]) < 2e-3 for s in sig):
                break
    log = page.evaluate("window.__ggLog")
    if cpu is not None:
        cpu.stop()
    times = [x[0] / 1000 for x in log]
    sigs = [np.array(x[1]).reshape(-1, 3) for x in log]
    final = sigs[-1]
    t_drawn = next(t for t, s in zip(times, sigs, strict=True) if _diff(s, final) < 5e-3)
    first = next((t for t, s in zip(times, sigs, strict=True) if s.std() > 5), None)
    return {
        "t_load_s": round(t_load, 3),
        "t_first_content_s": None if first is None else round(first, 3),
        "t_drawn_s": round(t_drawn, 3),
        "drawn_after_load_s": round(t_drawn - t_load, 3),
        "samples": len(log),
        "browser_cpu_to_drawn_s": None if cpu is None else round(cpu.at(t_drawn), 3),
    }


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--loads", type=int, default=3)
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=480)
    ap.add_argument("--candidates", type=int, default=20)
    ap.add_argument("--every-pixel", action="store_true", help="draw all points of the frame")
    ap.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "viewer.json")
    args = ap.parse_args()
    exe = find_chromium()
    load_before = round(os.getloadavg()[0], 2)
    with tempfile.TemporaryDirectory() as tmp:
        folder = write_synthetic_run(
            Path(tmp) / "run", width=args.width, height=args.height, n=args.candidates
        )
        server = serve(folder, port=0, block=False)
        try:
            url = f"http://127.0.0.1:{server.get_port()}/"
            view = server.gentlegrasp["view"]
            if args.every_pixel:
                view.density.value = "every pixel"
            drawn = {
                "points": len(view.pts),
                "stride": view.stride,
                "candidates": len(view.entries),
                "scene_nodes_for_grippers": len(view.batches),
            }
            loads = []
            with Browser(width=1024, height=768) as b:
                b.page.add_init_script(PROBE)
                cpu = CpuSampler(browser_pid(b._profile))
                for _ in range(args.loads):
                    loads.append(one_load(b.page, url, cpu))
                    print(loads[-1], flush=True)
        finally:
            server.stop()
    worst = max(x["drawn_after_load_s"] for x in loads)
    report = {
        "command": "python benchmarks/bench_viewer.py "
        + " ".join(
            f"--{k.replace('_', '-')} {v}"
            for k, v in vars(args).items()
            if k != "out" and v is not False
        ),
        "browser": exe,
        "webgl": "SwiftShader (software)",
        "machine": cpu_model(),
        "cpus": os.cpu_count(),
        "load_average_1min_before_after": [load_before, round(os.getloadavg()[0], 2)],
        "viewport": [1024, 768],
        "frame": [args.width, args.height],
        "candidates": args.candidates,
        "drawn": drawn,
        "loads": loads,
        "worst_drawn_after_load_s": worst,
        "median_drawn_after_load_s": statistics.median(x["drawn_after_load_s"] for x in loads),
        "median_browser_cpu_to_drawn_s": statistics.median(
            x["browser_cpu_to_drawn_s"] for x in loads
        ),
        "target_s": TARGET_S,
        "meets_target": worst <= TARGET_S,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.out, json.dumps(report, indent=1))
    print(
        f"{args.width}x{args.height}, {args.candidates} candidates: drawn "
        f"{report['median_drawn_after_load_s']:.2f} s (median), {worst:.2f} s (worst) after the "
        f"load event; target {TARGET_S} s: {'met' if report['meets_target'] else 'MISSED'}"
    )


if __name__ == "__main__":
    main()
