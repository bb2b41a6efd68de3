"""Each software WebGL back end of the viewer's headless Chromium gives the renderer it names
(Debian's Chromium; fails, not skips, when Chromium or Mesa is missing)."""

from __future__ import annotations

import pytest

from gentlegrasp._viewer.browser import GL_ARGS, Browser, chromium_args

pytestmark = pytest.mark.timeout(120)

RENDERER_JS = """() => {
  const g = document.getElementById('c').getContext('webgl2');
  if (!g) return 'no WebGL2';
  const e = g.getExtension('WEBGL_debug_renderer_info');
  return e ? g.getParameter(e.UNMASKED_RENDERER_WEBGL) : g.getParameter(g.RENDERER);
}"""

EXPECTED = {"swiftshader": "SwiftShader", "llvmpipe": "llvmpipe"}


@pytest.mark.parametrize("gl", sorted(GL_ARGS))
def test_each_back_end_gives_its_renderer(gl):
    with Browser(width=64, height=64, gl=gl) as b:
        b.page.set_content("<canvas id=c width=8 height=8></canvas>")
        renderer = b.page.evaluate(RENDERER_JS)
    assert EXPECTED[gl] in renderer, renderer


def test_an_unknown_back_end_is_refused():
    with pytest.raises(ValueError, match="gl 'opengl' is not allowed; expected one of swiftshader"):
        chromium_args("opengl")
