"""The viewer in a real browser: Debian's Chromium (never a downloaded one), headless with
software WebGL, driven by Python playwright. Fails (does not skip) when Chromium is missing:
scripts/setup.sh installs it for scripts/test.sh.

Checked on a synthetic 320 x 240 run with 6 candidates (gentlegrasp._viewer.synthetic):
the page loads, the 3D canvas is not blank, on load the scene lies left of the GUI panel (at
most UNDER_PANEL of its pixels under it) and its bounding box covers at least SCENE_FRACTION of
the canvas part left of the panel (no zooming), the page is framed for its own canvas, the
camera frustum is in view (its corners
projected with the page's camera inside the canvas left of the panel, no scene pixel on the
canvas' border), viser's software-WebGL notification is shown short (over no scene pixel) and
closes by itself, clicking the Rank slider changes which gripper is
highlighted (a pixel difference in the canvas, and back again), clicking a candidate's
gripper in the 3D canvas selects it (at the server, in the panel and on the canvas), and choosing a stiffness
colour map in the dropdown changes the image. The screenshots are kept as artifacts in
out/test-artifacts/viewer/ of the repository (or $GENTLEGRASP_ARTIFACTS/viewer/)."""

from __future__ import annotations

import os
import shutil
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from _viewer_helpers import frustum_points, project_look_at

from gentlegrasp._viewer.browser import (
    CANVAS_ONLY,
    PANEL_LEFT_JS,
    Browser,
    find_chromium,
    screenshot,
)
from gentlegrasp._viewer.scene import SOFTWARE_NOTICE, SOFTWARE_NOTICE_S, VIEW_FOV, canvases
from gentlegrasp._viewer.synthetic import write_synthetic_run
from gentlegrasp.viewer import serve

#: Least share of the canvas part left of the GUI panel that the scene's bounding box covers
#: on load (measured: 58 % at 1200 x 800; before the framing knew the panel the test asked 25 %
#: of the whole canvas, and 13.5 % of the scene's pixels were under the panel).
SCENE_FRACTION = 0.4
#: Most share of the scene's pixels under the GUI panel on load.
UNDER_PANEL = 0.005
#: A pixel differs from another when its channels differ by more than this in sum.
DIFF = 40

pytestmark = pytest.mark.timeout(120)

#: JavaScript: [left, top, right, bottom, text] (CSS pixels) of each notification shown.
NOTICES_JS = """() => [...document.querySelectorAll('.mantine-Notification-root')].map((e) => {
  const r = e.getBoundingClientRect(); return [r.left, r.top, r.right, r.bottom, e.innerText]; })"""

ARTIFACTS = (
    Path(
        os.environ.get("GENTLEGRASP_ARTIFACTS")
        or Path(__file__).resolve().parents[1] / "out" / "test-artifacts"
    )
    / "viewer"
)


def _canvas(page, path):
    page.evaluate("document.documentElement.classList.add('gg-canvas-only')")
    try:
        return screenshot(page, path)
    finally:
        page.evaluate("document.documentElement.classList.remove('gg-canvas-only')")


def _background(img: np.ndarray) -> np.ndarray:
    """(3,) the colour of the canvas' border (its outermost rows and columns): the background."""
    border = np.concatenate([img[0], img[-1], img[:, 0], img[:, -1]])
    return np.median(border, axis=0).astype(int)


def _screen(view, fov: float, W: int, H: int, pts: np.ndarray) -> np.ndarray:
    """Pixel coordinates (N, 2) of world points (N, 3) seen by a look-at camera (``view``:
    position / look_at / up; ``fov`` vertical, radians) on a W x H canvas."""
    xy, _ = project_look_at(view, fov, W / H, pts)
    x, yy = xy[:, 0], xy[:, 1]
    return np.stack([(x + 1) / 2 * W, (1 - yy) / 2 * H], axis=1)


def _rotation(q: np.ndarray) -> np.ndarray:
    """(3, 3) rotation matrix of a unit quaternion (w, x, y, z)."""
    w, x, y, z = (float(a) for a in q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def _exclusive_pixel(v, W: int, H: int) -> tuple[int, tuple[int, int]]:
    """A candidate k != the selected one and a canvas pixel covered by its gripper's boxes and
    by no other candidate's (projected with the initial camera, away from the panel on the
    right): clicking there can only hit candidate k."""
    import cv2

    P, Q, S, _ = v.box_arrays
    initial = v.views_for((W, H))["initial"]  # the page's view: framed for its canvas
    corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]) / 2
    masks = np.zeros((len(v.entries), H, W), np.uint8)
    for b in range(len(P)):
        R = _rotation(Q[b])
        pts = P[b] + (corners * S[b]) @ R.T
        xy = _screen(initial, VIEW_FOV, W, H, pts)
        cv2.fillConvexPoly(masks[v.box_owner[b]], cv2.convexHull(xy.astype(np.int32)), 1)
    masks[:, :, int(W * 0.6) :] = 0  # the panel floats over the right of the canvas
    best = (0.0, -1, (0, 0))
    for k in range(1, len(v.entries)):
        own = (masks[k] > 0) & (np.delete(masks, k, axis=0).max(axis=0) == 0)
        depth = cv2.distanceTransform(own.astype(np.uint8), cv2.DIST_L2, 3)
        if depth.max() > best[0]:
            yx = np.unravel_index(int(depth.argmax()), depth.shape)
            best = (float(depth.max()), k, (int(yx[1]), int(yx[0])))
    assert best[0] >= 4, f"no candidate has a 4-pixel patch of its own on the canvas: {best}"
    return best[1], best[2]


def _changed(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.abs(a.astype(int) - b.astype(int)).sum(axis=2) > DIFF


def _wait_for(cond, what: str, timeout: float = 30.0) -> None:
    t0 = time.time()
    while time.time() - t0 < timeout:
        if cond():
            return
        time.sleep(0.2)
    pytest.fail(f"timed out after {timeout} s waiting for {what}")


def _settled(page, path, *, timeout: float = 20.0) -> np.ndarray:
    """A canvas screenshot once two in a row agree (the client finished updating)."""
    prev = _canvas(page, path)
    t0 = time.time()
    while time.time() - t0 < timeout:
        time.sleep(0.4)
        cur = _canvas(page, path)
        if _changed(prev, cur).mean() < 1e-4:
            return cur
        prev = cur
    return prev


def test_viewer_in_chromium(tmp_path):
    try:
        find_chromium()
    except RuntimeError as e:
        pytest.fail(str(e))
    folder = write_synthetic_run(tmp_path / "run", width=320, height=240, n=6)
    server = serve(folder, port=0, block=False)
    h = server.gentlegrasp
    shots = tmp_path / "screenshots"
    shots.mkdir()
    try:
        with Browser(width=1000, height=700) as b:
            page = b.page
            page.goto(f"http://127.0.0.1:{server.get_port()}/")
            page.add_style_tag(content=CANVAS_ONLY)
            page.wait_for_selector("canvas")
            # viser's software-WebGL notification, shortened once the page has connected:
            # readable (its title and text shown) and, checked below, over no scene pixel
            # (viser's own, 8 lines tall, covered the frustum's apex: 879 scene pixels);
            # it closes by itself (checked at the end)
            title, body = SOFTWARE_NOTICE

            def notice():
                return [n for n in page.evaluate(NOTICES_JS) if title in n[4]]

            _wait_for(lambda: len(notice()) == 1, "the short software-WebGL notice", 20)
            x0, y0, x1, y1, text = notice()[0]
            assert body in text and "detected" not in text, text

            def drawn() -> bool:
                img = _canvas(page, shots / "load.png")
                return (np.abs(img.astype(int) - _background(img)).sum(axis=2) > DIFF).mean() > 0.05

            _wait_for(drawn, "the scene to be drawn on the canvas")
            img0 = _settled(page, shots / "load.png")
            bg = _background(img0)
            # viser's dark theme behind a transparent canvas: contrasts with the white bin
            assert bg.max() < 60, f"the background {bg.tolist()} is not dark"
            scene = np.abs(img0.astype(int) - bg).sum(axis=2) > DIFF
            assert scene.mean() > 0.05, "the canvas is blank (background only)"
            # framed left of the GUI panel, which floats over the right of the canvas
            left = int(page.evaluate(PANEL_LEFT_JS))
            assert 0.5 * img0.shape[1] < left < img0.shape[1], f"no GUI panel found ({left})"
            under = scene[:, left:].sum() / scene.sum()
            assert under <= UNDER_PANEL, f"{under:.1%} of the scene is under the panel on load"
            rows, cols = np.nonzero(scene)
            box = (rows.max() - rows.min() + 1) * (cols.max() - cols.min() + 1)
            box /= scene.shape[0] * left
            assert box >= SCENE_FRACTION, f"scene covers {box:.0%} of the part left of the panel"
            print(
                f"on load the scene's box covers {box:.0%} of the canvas left of the panel "
                f"(x < {left}), {under:.1%} of its pixels are under the panel"
            )
            # the camera frustum (drawn by default) is in view: its edges' end points, read
            # from the drawn node and projected with the camera the page shows (as the server
            # has it from the page), lie in the canvas left of the panel; and nothing drawn
            # touches the canvas' border (the frustum's apex ran off its top)
            client = next(iter(server.get_clients().values()))
            cam = client.camera
            seen_by = SimpleNamespace(
                position=cam.position, look_at=cam.look_at, up=cam.up_direction
            )
            Hc, Wc = img0.shape[:2]
            # the page is framed for its own canvas (not left with the 1200 x 800 default)
            assert canvases(server) == {client.client_id: (Wc, Hc)}
            want = h["view"].views_for((Wc, Hc))["initial"]
            np.testing.assert_allclose(cam.position, want.position, atol=1e-4)
            np.testing.assert_allclose(cam.look_at, want.look_at, atol=1e-4)
            xy = _screen(seen_by, float(cam.fov), Wc, Hc, frustum_points(h["view"].frustum))
            assert (xy[:, 0] >= 0).all() and (xy[:, 0] < left).all(), xy[:, 0]
            assert (xy[:, 1] >= 0).all() and (xy[:, 1] < Hc).all(), xy[:, 1]
            border = np.concatenate([scene[0], scene[-1], scene[:, 0], scene[:, -1]])
            assert not border.any(), f"{border.sum()} border pixels show the scene"
            # the software-WebGL notice (read as the page connected) is over no scene pixel
            covered = scene[int(y0) : int(np.ceil(y1)), int(x0) : int(np.ceil(x1))].sum()
            assert covered == 0, f"the software-WebGL notice covers {covered} scene pixels"
            screenshot(page, shots / "load_notice.png")  # the page as loaded, for a person

            # the Rank slider, clicked with the mouse (arrow keys would also turn the camera)
            # (its track container: the slider's root is a few pixels larger on every side,
            # and a press there outside the track container moves nothing)
            slider = page.locator(".mantine-Slider-root").nth(1)  # Point size is the first
            track = slider.locator(".mantine-Slider-trackContainer")
            bb = track.bounding_box()
            y = bb["y"] + bb["height"] / 2
            page.mouse.click(bb["x"] + bb["width"] * 0.2, y)  # 1 of 0..5
            _wait_for(lambda: h["rank"].value == 1, "the Rank slider to reach the server")
            img1 = _settled(page, shots / "rank1.png")
            moved = _changed(img0, img1).mean()
            assert moved > 0.002, f"moving the slider changed {moved:.2%} of the canvas"
            page.mouse.click(bb["x"] + 1, y)
            _wait_for(lambda: h["rank"].value == 0, "the Rank slider back to 0")
            back = _changed(img0, _settled(page, shots / "rank0.png")).mean()
            assert back < moved / 5, f"rank 0 again differs from the first view by {back:.2%}"

            # click-to-select: click a pixel where only candidate k's gripper is drawn
            k, (px, py) = _exclusive_pixel(h["view"], img0.shape[1], img0.shape[0])
            page.mouse.click(px, py)
            _wait_for(lambda: h["rank"].value == k, f"a click on candidate {k} to select it")
            page.get_by_text(f"rank {k}: score").wait_for(timeout=15_000)  # the panel follows
            img3 = _settled(page, shots / f"clicked_{k}.png")
            clicked = _changed(img0, img3).mean()
            assert clicked > 0.002, f"clicking candidate {k} changed {clicked:.2%} of the canvas"
            page.mouse.click(bb["x"] + 1, y)  # back to rank 0 for the colourings
            _wait_for(lambda: h["rank"].value == 0, "the Rank slider back to 0")
            _settled(page, shots / "rank0.png")

            # the colour map, chosen in the dropdown
            for mode in ("stiffness_gt", "error"):
                page.get_by_role("combobox", name="Colour by").click()
                page.get_by_role("option", name=mode, exact=True).click()
                _wait_for(lambda m=mode: h["colour"].value == m, f"colour {mode} at the server")
                img2 = _settled(page, shots / f"colour_{mode}.png")
                d = _changed(img0, img2).mean()
                assert d > 0.02, f"colouring by {mode} changed only {d:.2%} of the canvas"
            screenshot(page, shots / "panel.png")  # with the GUI, for a person to look at
            _wait_for(
                lambda: not page.evaluate(NOTICES_JS),
                "the software-WebGL notice to close by itself",
                SOFTWARE_NOTICE_S + 5,
            )
    finally:
        server.stop()
        shutil.copytree(shots, ARTIFACTS, dirs_exist_ok=True)
        print(f"viewer screenshots: {ARTIFACTS}")


def test_ci_installs_chromium_and_the_demo_does_not():
    """scripts/test.sh (CI) asks setup for the browser; the demo's setup stays without it."""
    root = Path(__file__).resolve().parents[1]
    test_sh = (root / "scripts" / "test.sh").read_text()
    demo_sh = (root / "scripts" / "demo.sh").read_text()
    assert "GENTLEGRASP_WITH_BROWSER=1 bash scripts/setup.sh" in test_sh
    assert "WITH_BROWSER" not in demo_sh and "bash scripts/setup.sh" in demo_sh
