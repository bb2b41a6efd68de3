"""How the viewer frames a scene on load, measured in a browser as tests/test_viewer_browser.py
does: the share of the scene's pixels under the GUI panel and the share of the canvas part left
of the panel that the scene's bounding box covers.

    python benchmarks/viewer_framing.py [--size 1200x800] FOLDER [FOLDER ...]

Debian's Chromium, headless, SwiftShader (gentlegrasp._viewer.browser); per folder a fresh
browser, `gentlegrasp view FOLDER` served on a free port, a canvas-only screenshot once two in
a row agree (the scene drawn and settled), the panel's left edge read from the page. The scene
is every pixel that differs from the canvas border's median colour by more than 40 (summed
over the channels)."""

from __future__ import annotations

import argparse
import time

import numpy as np

# the viewer's own headless-Chromium harness, shared with its tests (private)
from gentlegrasp._viewer.browser import CANVAS_ONLY, PANEL_LEFT_JS, Browser, screenshot
from gentlegrasp.viewer import serve

DIFF = 40


def _canvas(page) -> np.ndarray:
    page.evaluate("document.documentElement.classList.add('gg-canvas-only')")
    try:
        return screenshot(page).astype(int)
    finally:
        page.evaluate("document.documentElement.classList.remove('gg-canvas-only')")


def _scene(img: np.ndarray) -> np.ndarray:
    border = np.concatenate([img[0], img[-1], img[:, 0], img[:, -1]])
    return np.abs(img - np.median(border, axis=0)).sum(axis=2) > DIFF


def measure(folder: str, W: int, H: int, timeout: float = 120.0) -> dict[str, float]:
    server = serve(folder, port=0, block=False)
    try:
        with Browser(width=W, height=H) as b:
            page = b.page
            page.goto(f"http://127.0.0.1:{server.get_port()}/")
            page.add_style_tag(content=CANVAS_ONLY)
            page.get_by_text("Rank").first.wait_for(timeout=timeout * 1000)
            prev, t0 = _canvas(page), time.time()
            while time.time() - t0 < timeout:
                time.sleep(0.5)
                img = _canvas(page)
                if (np.abs(img - prev).sum(axis=2) > DIFF).mean() < 1e-4 and _scene(
                    img
                ).mean() > 0.02:
                    break
                prev = img
            left = int(page.evaluate(PANEL_LEFT_JS))
    finally:
        server.stop()
    sc = _scene(img)
    rows, cols = np.nonzero(sc)
    box = (rows.max() - rows.min() + 1) * (cols.max() - cols.min() + 1) / (H * left)
    return {"panel_left": left, "under_panel": sc[:, left:].sum() / sc.sum(), "box_left": box}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folders", nargs="+")
    ap.add_argument("--size", default="1200x800", help="viewport W x H, CSS pixels")
    args = ap.parse_args()
    W, H = (int(v) for v in args.size.lower().split("x"))
    for f in args.folders:
        m = measure(f, W, H)
        print(
            f"{f} at {W} x {H}: panel from x = {m['panel_left']}; {m['under_panel']:.1%} of the "
            f"scene's pixels under it; its box covers {m['box_left']:.0%} of the part left of it",
            flush=True,
        )


if __name__ == "__main__":
    main()
