"""Benchmark: how soon the viewer has drawn a 640 x 480 frame with 20 candidates in a browser.

    python benchmarks/bench_viewer.py [--out benchmarks/results/viewer.json] [--loads 3]
                                      [--browsers 1] [--gl swiftshader|llvmpipe]

Debian's Chromium, headless, software WebGL (``--gl``: Chromium's SwiftShader, the default and
what the browser tests use, or Mesa's llvmpipe through ANGLE on EGL; each fresh browser gets
an empty profile and an empty Mesa shader cache, so its first load is cold), driven by playwright
(gentlegrasp._viewer.browser). The run folder is synthetic (gentlegrasp._viewer.synthetic:
a bin with three items, 20 grippers); by default the viewer draws every 3rd pixel of the
640 x 480 frame (``MAX_DISPLAY_POINTS``; 34 240 valid points), ``--every-pixel`` all of them.

``--browsers`` times a browser is started with a new, empty profile (``--user-data-dir``, no
HTTP, code or shader cache); in each, ``--loads`` page loads: the first is the **cold** load
(a new browser process: the viewer's JavaScript and every shader compiled for the first
time), the others **warm** (the same browser, as when a page is opened again). Cold and warm
loads are summarised and judged separately.

Per load: ``t_load`` = the page's load event (Navigation Timing, from the start of
navigation). A script injected before the page's own (``PROBE``) samples the WebGL canvas
(64 x 48 points) every 100 ms, read back asynchronously (so that sampling does not stall the
page); once it has not changed for 3 s the last sample is the *final* frame, and
``t_drawn`` is the first sample that already equals it (under 0.5 % of the sample points
differing by more than 40 in the channel sum). The probe runs on the page's main thread, so
while a script blocks it (the viewer's client compiles the shaders of its default environment
map right after the scene's first frame: 0.3-0.4 s on a cold load) no sample is taken, and
``t_drawn`` is late by up to that long. The browser's own record of what it showed is taken
too: its DevTools screencast (``Screencast``) sends the composited frames of the whole
viewport with their swap times; ``t_shown`` is the first frame whose 64 x 48 thumbnail
already equals the last one's (the same test) where the page shows the WebGL canvas
(``CANVAS_CELLS``: not under the GUI panel, which may still be laying out text). The frames
it gets can only make it late (a frame composited while the previous one awaits its
acknowledgement is not sent); like the probe's, its test tells apart only changes of at least
0.5 % of the judged cells (a last change smaller than that, a 40 x 40 px patch of a 1024 x 768
canvas, counts as final already), and an overlay that ignores the pointer
(``pointer-events: none``) counts as canvas. Target (issue 12):
``t_shown - t_load`` <= 2 s, judged on the worst load; ``t_drawn`` is reported beside it.
Viewport 1024 x 768. The JSON also records the milestones of the viewer's start
(seconds from navigation: ``t_client_started_s`` the viewer's app has started (its websocket
worker is created), ``t_ws_connected_s`` / ``t_ws_message_batch_s`` the page has handled
the websocket's "connected" and first scene messages, ``t_cloud_drawn_s`` /
``t_grippers_drawn_s`` the draw calls of the point cloud / of the 20 grippers were issued),
the browser's CPU seconds from navigation to the drawn frame (all its processes, and by
process type: the GPU process does the software WebGL) and the machine's load average: software WebGL
shares the CPU, so a busy machine slows every frame. Prints and writes JSON.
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
from typing import Any

import numpy as np
from _machine import SPEED_PROBE_NOTE, cpu_model, speed_probe

# the viewer's own headless-Chromium harness and synthetic run, shared with its tests (private)
from gentlegrasp._viewer.browser import GL_ARGS, Browser, find_chromium
from gentlegrasp._viewer.synthetic import write_synthetic_run
from gentlegrasp.io import atomic_write_text
from gentlegrasp.viewer import serve

TARGET_S = 2.0


#: Injected before the page's scripts (``performance.now()``: ms since the navigation
#: started). Every 100 ms a 64 x 48 grid of the WebGL canvas' pixels is read back
#: *asynchronously* (WebGL2: ``readPixels`` into a pixel-pack buffer, a fence, and the copy
#: once the fence has passed, in a later tick), so sampling never makes the page's main thread
#: wait for the GPU process: a synchronous ``readPixels`` every 100 ms stalls it until every
#: queued frame is drawn, which on the first load of a fresh browser (shaders not compiled
#: yet) delayed the very frame being timed. A sample is stamped with the time its
#: ``readPixels`` was issued: it shows what had been drawn by then. The milestones of the
#: viewer's start are logged too (``__ggMarks``): the websocket worker created (the client's
#: app has started), its "connected" and first "message_batch" messages, the first frame that
#: issues the draw call of the point cloud (``window.__ggPoints`` points) and the first that
#: issues the batched grippers (instanced draws).
PROBE = """
(() => {
  const M = window.__ggMarks = {};
  const mark = (k) => { if (!(k in M)) M[k] = performance.now(); };
  const orig = HTMLCanvasElement.prototype.getContext;
  const patched = new WeakSet();
  HTMLCanvasElement.prototype.getContext = function (type, attrs) {
    const gl = type === "webgl2" || type === "webgl";
    const ctx = orig.call(this, type, gl ? Object.assign({}, attrs || {}, {preserveDrawingBuffer: true}) : attrs);
    if (gl && ctx && this.width > 8) window.__ggGL = ctx;
    const P = ctx && gl ? Object.getPrototypeOf(ctx) : null;
    if (P && !patched.has(P)) {
      patched.add(P);
      const da = P.drawArrays, dei = P.drawElementsInstanced;
      P.drawArrays = function (m, f, n) {
        if (window.__ggPoints && n === window.__ggPoints) mark("cloud_drawn");
        return da.call(this, m, f, n);
      };
      if (dei) P.drawElementsInstanced = function (m, n, t, o, k) {
        if (window.__ggBoxes && k === window.__ggBoxes) mark("grippers_drawn");
        return dei.call(this, m, n, t, o, k);
      };
    }
    return ctx;
  };
  const OW = window.Worker;
  window.Worker = function (...a) {
    mark("client_started");
    const w = new OW(...a);
    w.addEventListener("message", (e) => { const t = e.data && e.data.type; if (t) mark("ws_" + t); });
    return w;
  };
  window.Worker.prototype = OW.prototype;
  window.__ggLog = [];
  const NX = 64, NY = 48, pending = [];
  setInterval(() => {
    const gl = window.__ggGL;
    if (!gl || !gl.fenceSync) return;
    const w = gl.drawingBufferWidth, h = gl.drawingBufferHeight;
    if (w < NX || h < NY) return;
    if (pending.length && pending[0].gl !== gl) pending.length = 0;  // a new context
    const prevPack = gl.getParameter(gl.PIXEL_PACK_BUFFER_BINDING);
    while (pending.length && gl.getSyncParameter(pending[0].sync, gl.SYNC_STATUS) === gl.SIGNALED) {
      const p = pending.shift();
      const px = new Uint8Array(p.w * p.h * 4);
      gl.bindBuffer(gl.PIXEL_PACK_BUFFER, p.buf);
      gl.getBufferSubData(gl.PIXEL_PACK_BUFFER, 0, px);
      gl.deleteBuffer(p.buf);  // a fresh buffer per sample keeps the readback shadow copy
      gl.deleteSync(p.sync);
      const sig = [];
      for (let j = 0; j < NY; j++) for (let i = 0; i < NX; i++) {
        const k = 4 * (Math.floor((j + 0.5) * p.h / NY) * p.w + Math.floor((i + 0.5) * p.w / NX));
        sig.push(px[k], px[k + 1], px[k + 2]);
      }
      window.__ggLog.push([p.t, sig]);
    }
    if (pending.length < 30) {
      const prevRead = gl.getParameter(gl.READ_FRAMEBUFFER_BINDING);
      const p = {gl, w, h, buf: gl.createBuffer(), t: performance.now()};
      gl.bindBuffer(gl.PIXEL_PACK_BUFFER, p.buf);
      gl.bufferData(gl.PIXEL_PACK_BUFFER, w * h * 4, gl.STREAM_READ);
      gl.bindFramebuffer(gl.READ_FRAMEBUFFER, null);  // the canvas, not a render target
      gl.readPixels(0, 0, w, h, gl.RGBA, gl.UNSIGNED_BYTE, 0);
      gl.bindFramebuffer(gl.READ_FRAMEBUFFER, prevRead);
      p.sync = gl.fenceSync(gl.SYNC_GPU_COMMANDS_COMPLETE, 0);
      gl.flush();
      pending.push(p);
    }
    gl.bindBuffer(gl.PIXEL_PACK_BUFFER, prevPack);
  }, 100);
  // whether the samples of the last ``ms`` have not changed (the Python criterion below)
  window.__ggQuiet = (ms) => {
    const L = window.__ggLog;
    if (!L.length || L[L.length - 1][0] - L[0][0] < ms) return false;
    const last = L[L.length - 1][1], n = last.length / 3, t = L[L.length - 1][0];
    let mean = 0, sq = 0;
    for (const v of last) { mean += v; sq += v * v; }
    mean /= last.length;
    if (Math.sqrt(sq / last.length - mean * mean) <= 5) return false;
    for (let q = L.length - 1; q >= 0 && L[q][0] >= t - ms; q--) {
      const s = L[q][1];
      let bad = 0;
      for (let i = 0; i < n; i++) {
        const d = Math.abs(s[3 * i] - last[3 * i]) + Math.abs(s[3 * i + 1] - last[3 * i + 1]) + Math.abs(s[3 * i + 2] - last[3 * i + 2]);
        if (d > 40) bad++;
      }
      if (bad / n >= 2e-3) return false;
    }
    return true;
  };
})();
"""


def _tree_cpu_s(root: int) -> dict[str, float]:
    """CPU seconds (user + system) used so far by process ``root`` and its descendants, by
    Chromium process type (``browser``, ``gpu-process``, ``renderer``, ``utility``, ...; from
    ``--type=`` on the command line; Linux /proc, {} where unreadable). Chromium's renderer
    and GPU (SwiftShader) processes are children of its browser process."""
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
    out: dict[str, float] = {}
    todo = [root]
    while todo:
        p = todo.pop()
        try:  # Chromium rewrites its argv: one string with spaces, or NUL-separated
            with open(f"/proc/{p}/cmdline", "rb") as f:
                args = f.read().replace(b"\0", b" ").split()
        except OSError:
            args = []
        kind = next((a[7:].decode() for a in args if a.startswith(b"--type=")), "browser")
        out[kind] = out.get(kind, 0.0) + cpu.get(p, 0.0)
        todo.extend(c for c, pp in parent.items() if pp == p)
    return out


class CpuSampler:
    """Samples :func:`_tree_cpu_s` of the browser every 50 ms in a thread: ``at(t)`` is the CPU
    time (s, by process type and ``total``) used between :meth:`start` and ``t`` seconds
    after it (linear between samples)."""

    def __init__(self, root: int) -> None:
        self.root = root
        self.samples: list[tuple[float, dict[str, float]]] = []
        self._stop = threading.Event()

    def start(self) -> None:
        self.t0, self.c0 = time.perf_counter(), _tree_cpu_s(self.root)
        self.samples = [(0.0, {})]
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(0.05):
            c = _tree_cpu_s(self.root)
            t = time.perf_counter() - self.t0
            self.samples.append((t, {k: v - self.c0.get(k, 0.0) for k, v in c.items()}))

    def stop(self) -> None:
        self._stop.set()
        self._thread.join()

    def at(self, t: float) -> dict[str, float]:
        ts = [x[0] for x in self.samples]
        kinds = sorted({k for _, c in self.samples for k in c})
        out = {k: float(np.interp(t, ts, [c.get(k, 0.0) for _, c in self.samples])) for k in kinds}
        out["total"] = sum(out.values())
        return out


class Screencast:
    """The frames the browser composites, as its DevTools screencast sends them
    (``Page.startScreencast``, JPEG): ``frames`` is a list of (swap time, seconds since the
    epoch; the (48, 64, 3) uint8 thumbnail of the whole viewport). Unlike the in-page probe,
    it does not wait for the page's main thread, so a script that blocks the page after a
    frame was drawn (compiling a shader, say) does not delay it. One frame is sent at a time,
    the next only after the previous one is acknowledged (in playwright's event loop: the
    caller must keep calling into playwright, e.g. ``page.wait_for_timeout``); frames composited
    in between are not sent, so the frames sent can only make the time late (the judging, in
    :meth:`first_final`, ignores changes under 0.5 % of the cells)."""

    def __init__(self, page: Any) -> None:
        self.cdp = page.context.new_cdp_session(page)
        self.frames: list[tuple[float, np.ndarray]] = []
        self.cdp.on("Page.screencastFrame", self._on_frame)

    def _on_frame(self, p: dict[str, Any]) -> None:
        import base64

        import cv2

        self.cdp.send("Page.screencastFrameAck", {"sessionId": p["sessionId"]})
        im = cv2.imdecode(np.frombuffer(base64.b64decode(p["data"]), np.uint8), cv2.IMREAD_COLOR)
        if im is not None:
            thumb = cv2.resize(im, (64, 48), interpolation=cv2.INTER_AREA)
            self.frames.append((float(p["metadata"]["timestamp"]), thumb))

    def start(self) -> None:
        self.frames = []
        self.cdp.send("Page.startScreencast", {"format": "jpeg", "quality": 50})

    def stop(self) -> None:
        self.cdp.send("Page.stopScreencast")

    def first_final(self, origin_s: float, mask: np.ndarray) -> tuple[float | None, int]:
        """(seconds from ``origin_s`` (epoch) to the first frame that already shows the last
        frame's picture in the thumbnail cells ``mask`` (48, 64) bool (as :func:`_diff`
        judges; cells next to one outside the mask are left out too), number of frames);
        (None, n) when no frame came or the mask is empty."""
        # a thumbnail cell averages its pixels: one next to an overlay sees part of it
        inner = mask.copy()
        inner[1:] &= mask[:-1]
        inner[:-1] &= mask[1:]
        inner[:, 1:] &= inner[:, :-1].copy()
        inner[:, :-1] &= inner[:, 1:].copy()
        if not self.frames or not inner.any():
            return None, len(self.frames)
        final = self.frames[-1][1][inner]
        t = next(t for t, im in self.frames if _diff(im[inner], final) < 5e-3)
        return t - origin_s, len(self.frames)


#: (48, 64) cells of the viewport (row-major, from the top) whose centre shows the WebGL
#: canvas itself, not an element laid over it (the GUI panel, a notification).
CANVAS_CELLS = """
(() => {
  const c = window.__ggGL && window.__ggGL.canvas, out = [];
  for (let j = 0; j < 48; j++) for (let i = 0; i < 64; i++)
    out.push(!!c && document.elementFromPoint((i + 0.5) * innerWidth / 64,
                                              (j + 0.5) * innerHeight / 48) === c);
  return out;
})()
"""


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
    page,
    url: str,
    cpu: CpuSampler | None = None,
    screencast: Screencast | None = None,
    *,
    settle_s: float = 25.0,
    quiet_s: float = 3.0,
) -> dict[str, Any]:
    """Times (s, from the start of navigation) of one page load; see the module docstring.
    With ``cpu``: also the browser's CPU seconds from the navigation to the drawn frame (in
    all, and by process type). With ``screencast``: also when the browser first composited
    the final picture (``t_shown_s``)."""
    page.goto("about:blank")
    if cpu is not None:
        cpu.start()
    if screencast is not None:
        screencast.start()
    la = os.getloadavg()[0]
    page.goto(url, wait_until="load")
    nav = page.evaluate(
        "(() => { const n = performance.getEntriesByType('navigation')[0];"
        " return [n.domContentLoadedEventEnd, n.loadEventEnd]; })()"
    )
    t_load = nav[1] / 1000
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < settle_s:  # until the canvas has not changed for quiet_s
        page.wait_for_timeout(500)  # (not time.sleep: playwright's events, the screencast's, run)
        if page.evaluate("(ms) => window.__ggQuiet(ms)", quiet_s * 1000):
            break
    log, marks, origin_ms = page.evaluate(
        "[window.__ggLog, window.__ggMarks, performance.timeOrigin]"
    )
    if cpu is not None:
        cpu.stop()
    shown, n_frames = None, 0
    if screencast is not None:
        screencast.stop()
        mask = np.array(page.evaluate(CANVAS_CELLS), bool).reshape(48, 64)
        shown, n_frames = screencast.first_final(origin_ms / 1000, mask)
    if not log:
        raise RuntimeError("no canvas sample was read back (no WebGL2 canvas on the page?)")
    times = [x[0] / 1000 for x in log]
    sigs = [np.array(x[1]).reshape(-1, 3) for x in log]
    final = sigs[-1]
    t_drawn = next(t for t, s in zip(times, sigs, strict=True) if _diff(s, final) < 5e-3)
    first = next((t for t, s in zip(times, sigs, strict=True) if s.std() > 5), None)
    c = cpu.at(t_drawn) if cpu is not None else None
    return {
        "load_average_1min": round(la, 2),
        "t_dom_content_loaded_s": round(nav[0] / 1000, 3),
        "t_load_s": round(t_load, 3),
        **{f"t_{k}_s": round(v / 1000, 3) for k, v in sorted(marks.items(), key=lambda x: x[1])},
        "t_first_content_s": None if first is None else round(first, 3),
        "t_drawn_s": round(t_drawn, 3),
        "drawn_after_load_s": round(t_drawn - t_load, 3),
        "t_shown_s": None if shown is None else round(shown, 3),
        "shown_after_load_s": None if shown is None else round(shown - t_load, 3),
        "screencast_frames": n_frames,
        "samples": len(log),
        "browser_cpu_to_drawn_s": None if c is None else round(c["total"], 3),
        "browser_cpu_to_drawn_by_process_s": None
        if c is None
        else {k: round(v, 3) for k, v in c.items() if k != "total" and v >= 0.005},
    }


def _stats(xs: list[float]) -> dict[str, float]:
    return {
        "median": round(statistics.median(xs), 3),
        "min": round(min(xs), 3),
        "max": round(max(xs), 3),
    }


def _summary(loads: list[dict[str, Any]]) -> dict[str, Any]:
    """Median / min / max over ``loads`` of when the final picture was shown (composited,
    the judged time) and drawn (the in-page probe), after the load event and from
    navigation, and of the browser's CPU seconds; whether the worst shown time meets the
    target."""
    shown = [x["shown_after_load_s"] for x in loads if x["shown_after_load_s"] is not None]
    nav = [x["t_shown_s"] for x in loads if x["t_shown_s"] is not None]
    missing = len(loads) - len(shown)  # no screencast frame came: judged as not met
    return {
        "loads": len(loads),
        "loads_without_shown_time": missing,
        "shown_after_load_s": _stats(shown) if shown else None,
        "drawn_after_load_s": _stats([x["drawn_after_load_s"] for x in loads]),
        "shown_from_navigation_s": _stats(nav) if nav else None,
        "drawn_from_navigation_s": _stats([x["t_drawn_s"] for x in loads]),
        "browser_cpu_to_drawn_s": _stats([x["browser_cpu_to_drawn_s"] for x in loads]),
        "load_average_1min": _stats([x["load_average_1min"] for x in loads]),
        "meets_target": not missing and max(shown) <= TARGET_S,
    }


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--loads", type=int, default=3, help="page loads per browser (>= 1)")
    ap.add_argument(
        "--browsers",
        type=int,
        default=1,
        help="fresh browsers (each its own new --user-data-dir): each one's first load is a "
        "cold load, the others warm (>= 1)",
    )
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=480)
    ap.add_argument("--candidates", type=int, default=20)
    ap.add_argument("--every-pixel", action="store_true", help="draw all points of the frame")
    ap.add_argument(
        "--gl",
        choices=sorted(GL_ARGS),
        default="swiftshader",
        help="software WebGL: Chromium's SwiftShader (the default, as in the browser tests) "
        "or Mesa's llvmpipe (ANGLE on EGL)",
    )
    ap.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "viewer.json")
    args = ap.parse_args()
    for opt in ("loads", "browsers", "width", "height", "candidates"):
        if getattr(args, opt) < 1:
            ap.error(f"--{opt} {getattr(args, opt)}: expected a whole number >= 1")
    exe = find_chromium()
    load_before = round(os.getloadavg()[0], 2)
    probe_before = speed_probe()
    cold, warm = [], []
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
                "gripper_boxes": len(view.box_owner),
            }
            sizes = (
                f"window.__ggPoints = {len(view.pts)}; window.__ggBoxes = {len(view.box_owner)};"
            )
            for _ in range(args.browsers):
                with Browser(width=1024, height=768, gl=args.gl) as b:  # a new profile folder each
                    b.page.add_init_script(sizes)
                    b.page.add_init_script(PROBE)
                    cpu = CpuSampler(browser_pid(b._profile))  # the harness's profile folder
                    cast = Screencast(b.page)
                    for k in range(args.loads):
                        (warm if k else cold).append(one_load(b.page, url, cpu, cast))
                        print("warm" if k else "COLD", (warm if k else cold)[-1], flush=True)
        finally:
            server.stop()
    loads = cold + warm
    report = {
        "command": "python benchmarks/bench_viewer.py "
        + " ".join(
            f"--{k.replace('_', '-')}" + ("" if v is True else f" {v}")
            for k, v in vars(args).items()
            if k != "out" and v is not False
        ),
        "browser": exe,
        "webgl": {"swiftshader": "SwiftShader (software)", "llvmpipe": "Mesa llvmpipe (software)"}[
            args.gl
        ],
        "machine": cpu_model(),
        "cpus": os.cpu_count(),
        "speed_probe_before_after": [probe_before, speed_probe()],
        "speed_probe_note": SPEED_PROBE_NOTE,
        "load_average_1min_before_after": [load_before, round(os.getloadavg()[0], 2)],
        "viewport": [1024, 768],
        "frame": [args.width, args.height],
        "candidates": args.candidates,
        "drawn": drawn,
        "target_s": TARGET_S,
        "cold": _summary(cold),
        "warm": _summary(warm) if warm else None,
        "meets_target": all(
            x["shown_after_load_s"] is not None and x["shown_after_load_s"] <= TARGET_S
            for x in loads
        ),
        "cold_loads": cold,
        "warm_loads": warm,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.out, json.dumps(report, indent=1))
    for name, runs in (("cold (fresh profile)", cold), ("warm", warm)):
        if runs:
            r = _summary(runs)
            sh, d, la = r["shown_after_load_s"], r["drawn_after_load_s"], r["load_average_1min"]
            shown = (
                f"shown {sh['median']:.2f} s (median of {len(runs) - r['loads_without_shown_time']}),"
                f" {sh['max']:.2f} s (worst)"
                if sh
                else "no screencast frame came"
            )
            if sh and r["loads_without_shown_time"]:
                shown += f", {r['loads_without_shown_time']} load(s) without a screencast frame"
            print(
                f"{args.width}x{args.height}, {args.candidates} candidates, {args.gl}, {name}: "
                f"{shown} after the "
                f"load event (in-page probe: drawn {d['median']:.2f} / {d['max']:.2f} s), browser "
                f"CPU {r['browser_cpu_to_drawn_s']['median']:.2f} s, load average "
                f"{la['min']:.1f}-{la['max']:.1f}; target {TARGET_S} s: "
                f"{'met' if r['meets_target'] else 'MISSED'}"
            )
    pb, pa = report["speed_probe_before_after"]
    print(
        f"machine speed probe (CPU ms, before / after; {cpu_model()}): python "
        f"{pb['python_cpu_ms']} / {pa['python_cpu_ms']}, opencv {pb['opencv_cpu_ms']} / "
        f"{pa['opencv_cpu_ms']}"
    )


if __name__ == "__main__":
    main()
