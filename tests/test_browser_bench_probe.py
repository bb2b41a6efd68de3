"""The canvas probe of benchmarks/bench_viewer.py in a real browser (Debian's Chromium,
headless, software WebGL; fails, not skips, when Chromium is missing): on a page of its own
(no viser) whose WebGL2 canvas is four flat quadrants, the probe's asynchronous read-backs
give the 64 x 48 samples of the image (the expected grid is computed here from the quadrant
layout, rows from the bottom as ``readPixels`` counts them), read the canvas and not the
render target the page has bound, leave the page's GL bindings as they were, see a later
frame change (stamped no earlier than the change) and report the canvas quiet only once it
has not changed for the asked time."""

from __future__ import annotations

import importlib.util
import sys
import time
import urllib.parse
from pathlib import Path

import numpy as np
import pytest

from gentlegrasp._viewer.browser import Browser

pytestmark = pytest.mark.timeout(120)

BENCH = Path(__file__).resolve().parents[1] / "benchmarks"
W, H = 320, 240
RED, GREEN, BLUE, WHITE, BLACK = (255, 0, 0), (0, 255, 0), (0, 0, 255), (255, 255, 255), (0, 0, 0)

#: A canvas cleared in quadrants (GL coordinates: y = 0 at the bottom), with a magenta
#: render target left bound for reading; after ``window.change()`` the top-right quadrant is
#: black. ``window.changedAt`` = performance.now() of that change.
PAGE = f"""<!doctype html><html><body style="margin:0">
<canvas id="c" width="{W}" height="{H}"></canvas>
<script>
const gl = document.getElementById("c").getContext("webgl2");
function quad(x, y, c) {{
  gl.scissor(x, y, {W // 2}, {H // 2});
  gl.clearColor(c[0] / 255, c[1] / 255, c[2] / 255, 1);
  gl.clear(gl.COLOR_BUFFER_BIT);
}}
function draw(topRight) {{
  gl.bindFramebuffer(gl.DRAW_FRAMEBUFFER, null);
  gl.enable(gl.SCISSOR_TEST);
  quad(0, 0, {list(RED)}); quad({W // 2}, 0, {list(GREEN)});
  quad(0, {H // 2}, {list(BLUE)}); quad({W // 2}, {H // 2}, topRight);
  gl.disable(gl.SCISSOR_TEST);
}}
draw({list(WHITE)});
const tex = gl.createTexture();
gl.bindTexture(gl.TEXTURE_2D, tex);
gl.texImage2D(gl.TEXTURE_2D, 0, gl.RGBA, 8, 8, 0, gl.RGBA, gl.UNSIGNED_BYTE, null);
window.fbo = gl.createFramebuffer();
gl.bindFramebuffer(gl.FRAMEBUFFER, window.fbo);
gl.framebufferTexture2D(gl.FRAMEBUFFER, gl.COLOR_ATTACHMENT0, gl.TEXTURE_2D, tex, 0);
gl.clearColor(1, 0, 1, 1);
gl.clear(gl.COLOR_BUFFER_BIT);
gl.bindFramebuffer(gl.DRAW_FRAMEBUFFER, null);  // reading stays on the magenta target
window.gl = gl;
window.change = () => {{ window.changedAt = performance.now(); draw({list(BLACK)}); }};
</script></body></html>"""


def _bench():
    sys.path.insert(0, str(BENCH))  # bench_viewer imports _machine from its folder
    try:
        spec = importlib.util.spec_from_file_location("gg_bench_viewer", BENCH / "bench_viewer.py")
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
    finally:
        sys.path.remove(str(BENCH))
    return mod


def _expected(top_right: tuple[int, int, int]) -> np.ndarray:
    """(48 * 64, 3) the probe's sample grid of the quadrant image, independently: sample
    (i, j) is pixel column floor((i + 0.5) W / 64) of row floor((j + 0.5) H / 48) counted
    from the bottom."""
    out = []
    for j in range(48):
        y = int((j + 0.5) * H / 48)
        for i in range(64):
            x = int((i + 0.5) * W / 64)
            if y < H // 2:
                out.append(RED if x < W // 2 else GREEN)
            else:
                out.append(BLUE if x < W // 2 else top_right)
    return np.array(out)


def _wait_samples(page, n: int, timeout_s: float = 20.0) -> list:
    t0 = time.time()
    while time.time() - t0 < timeout_s:
        log = page.evaluate("window.__ggLog")
        if len(log) >= n:
            return log
        time.sleep(0.2)
    raise AssertionError(f"the probe read back {len(log)} samples in {timeout_s} s, expected {n}")


def test_probe_reads_the_canvas_asynchronously():
    bench = _bench()
    url = "data:text/html," + urllib.parse.quote(PAGE)
    with Browser(width=W + 40, height=H + 40) as b:
        b.page.add_init_script(bench.PROBE)
        b.page.goto(url)
        log = _wait_samples(b.page, 3)
        first = np.array(log[-1][1]).reshape(-1, 3)
        np.testing.assert_array_equal(first, _expected(WHITE))
        # the page's bindings are untouched: reading still goes to its render target
        fbo_bound, pack = b.page.evaluate(
            "[gl.getParameter(gl.READ_FRAMEBUFFER_BINDING) === window.fbo,"
            " gl.getParameter(gl.PIXEL_PACK_BUFFER_BINDING)]"
        )
        assert fbo_bound and pack is None
        time.sleep(1.2)  # > 1 s of unchanged samples
        assert b.page.evaluate("window.__ggQuiet(1000)")
        changed_at = b.page.evaluate("window.change(); window.changedAt")
        t0 = time.time()
        while time.time() - t0 < 20:  # until a sample issued after the change is back
            log, quiet = b.page.evaluate("[window.__ggLog, window.__ggQuiet(1000)]")
            if log[-1][0] > changed_at:
                break
            time.sleep(0.05)
        assert log[-1][0] > changed_at, "no sample after the change"
        if log[-1][0] - changed_at < 900:  # the window holds samples from before the change
            assert not quiet
        after = [(t, np.array(s).reshape(-1, 3)) for t, s in log if t > changed_at]
        np.testing.assert_array_equal(after[-1][1], _expected(BLACK))
        before = [(t, np.array(s).reshape(-1, 3)) for t, s in log if t < changed_at]
        assert before and all((s == _expected(WHITE)).all() for _, s in before)
        time.sleep(1.2)
        assert b.page.evaluate("window.__ggQuiet(1000)")


def test_screencast_times_the_canvas_and_ignores_overlays():
    """The benchmark's screencast time of a canvas change: not before the change (swap
    times, not capture times), and judged only where the canvas shows: a DOM overlay that
    changes later moves the time only when the mask is dropped."""
    bench = _bench()
    overlay = (
        '<div id="o" style="position:fixed;left:0;top:0;width:120px;height:80px;'
        'background:#0f0"></div>'
    )
    url = "data:text/html," + urllib.parse.quote(PAGE.replace("</body>", overlay + "</body>"))
    with Browser(width=W + 40, height=H + 40) as b:
        b.page.add_init_script(bench.PROBE)
        cast = bench.Screencast(b.page)
        cast.start()
        b.page.goto(url)
        b.page.wait_for_timeout(1000)
        origin = b.page.evaluate("performance.timeOrigin") / 1000
        changed = origin + b.page.evaluate("window.change(); window.changedAt") / 1000
        b.page.wait_for_timeout(800)
        moved = (
            origin
            + b.page.evaluate(
                "document.getElementById('o').style.background = '#f0f'; performance.now()"
            )
            / 1000
        )
        b.page.wait_for_timeout(1000)
        cast.stop()
        mask = np.array(b.page.evaluate(bench.CANVAS_CELLS), bool).reshape(48, 64)
    # the overlay (top-left 120 x 80 px of the 360 x 280 viewport) and the body margin
    # outside the 320 x 240 canvas are not canvas; the rest is
    ys, xs = np.mgrid[0:48, 0:64]
    px, py = (xs + 0.5) * (W + 40) / 64, (ys + 0.5) * (H + 40) / 48
    on_canvas = (px < W) & (py < H) & ~((px < 120) & (py < 80))
    assert (mask == on_canvas).mean() > 0.97, mask.astype(int)
    t_masked, n = cast.first_final(0.0, mask)
    assert n >= 2
    assert changed - 0.02 <= t_masked < moved, (changed, t_masked, moved)
    t_all, _ = cast.first_final(0.0, np.ones((48, 64), bool))
    assert t_all >= moved - 0.02, (t_all, moved)
