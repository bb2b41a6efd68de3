"""Headless Chromium for the viewer's browser test and benchmark (Debian's ``chromium``,
driven by Python ``playwright``; never a downloaded browser)."""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

#: Software WebGL back ends for a machine without a GPU: Chromium's bundled SwiftShader (its
#: default fallback; the tests and the benchmark use it), or Mesa's llvmpipe through ANGLE on EGL
#: (the Mesa the project's setup installs for MuJoCo). With an empty Mesa shader cache llvmpipe's
#: first load is slower than SwiftShader's; with a warm one faster (docs/viewer.md).
GL_ARGS = {
    "swiftshader": ["--use-angle=swiftshader", "--enable-unsafe-swiftshader"],
    "llvmpipe": ["--use-gl=angle", "--use-angle=gl-egl"],
}


#: CSS that hides every overlay (GUI panel, notifications) while ``html`` has the class
#: ``gg-canvas-only``, so that a screenshot shows only the 3D canvas.
CANVAS_ONLY = (
    "html.gg-canvas-only * {visibility: hidden !important}"
    " html.gg-canvas-only canvas {visibility: visible !important}"
)
#: JavaScript (for ``page.evaluate``): the left edge, CSS pixels, of viser's control panel (the
#: tall panel floating over the right of the canvas); the page's width when there is none.
PANEL_LEFT_JS = """() => { let left = innerWidth;
  for (const e of document.querySelectorAll('.mantine-Paper-root')) {
    const r = e.getBoundingClientRect();
    if (r.height > 0.3 * innerHeight && r.left > 0.3 * innerWidth) left = Math.min(left, r.left);
  }
  return left; }"""


def chromium_args(gl: str = "swiftshader") -> list[str]:
    """Headless Chromium flags for the software WebGL back end ``gl`` (a key of ``GL_ARGS``)."""
    if gl not in GL_ARGS:
        raise ValueError(f"gl {gl!r} is not allowed; expected one of {', '.join(GL_ARGS)}")
    return ["--headless", "--no-sandbox", *GL_ARGS[gl], "--ignore-gpu-blocklist"]


CHROMIUM_ARGS = chromium_args()


def find_chromium() -> str:
    """Path of the system Chromium (``$GENTLEGRASP_CHROMIUM``, else ``chromium`` /
    ``chromium-browser`` on PATH); RuntimeError naming what to install when there is none."""
    env = os.environ.get("GENTLEGRASP_CHROMIUM")
    if env:
        if not Path(env).is_file():
            raise RuntimeError(f"GENTLEGRASP_CHROMIUM={env}: no such file")
        return env
    for name in ("chromium", "chromium-browser"):
        p = shutil.which(name)
        if p:
            return p
    raise RuntimeError(
        "Chromium is not installed: the viewer's browser test needs Debian's `chromium` "
        "(bash scripts/setup.sh installs it with GENTLEGRASP_WITH_BROWSER=1, which "
        "scripts/test.sh sets; or: sudo apt-get install chromium)"
    )


class Browser:
    """A headless Chromium page (context manager) with a fresh profile folder."""

    def __init__(self, *, width: int = 1000, height: int = 700, gl: str = "swiftshader") -> None:
        self.size = (width, height)
        self.args = chromium_args(gl)

    def __enter__(self) -> Browser:
        from playwright.sync_api import sync_playwright

        exe = find_chromium()
        self._profile = tempfile.mkdtemp(prefix="gentlegrasp-chromium-")
        self._pw = sync_playwright().start()
        try:
            self.context = self._pw.chromium.launch_persistent_context(
                self._profile,
                executable_path=exe,
                args=self.args,
                # Mesa keeps compiled shaders in ~/.cache/mesa_shader_cache across browsers; a
                # fresh profile gets a fresh, empty cache too, so a first load is really cold
                env={**os.environ, "MESA_SHADER_CACHE_DIR": str(Path(self._profile) / "mesa")},
                headless=True,
                viewport={"width": self.size[0], "height": self.size[1]},
            )
        except BaseException:
            self._pw.stop()
            shutil.rmtree(self._profile, ignore_errors=True)
            raise
        self.page = self.context.pages[0] if self.context.pages else self.context.new_page()
        return self

    def __exit__(self, *exc: object) -> None:
        try:
            self.context.close()
        finally:
            self._pw.stop()
            shutil.rmtree(self._profile, ignore_errors=True)


def screenshot(page: Any, path: str | Path | None = None) -> np.ndarray:
    """(H, W, 3) uint8 RGB screenshot of the page (also saved to ``path`` when given)."""
    import cv2

    png = page.screenshot(path=str(path) if path else None)
    img = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
