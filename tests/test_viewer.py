"""The web viewer: loading every output layout, the gripper geometry at the fingertip depth,
camera framing, colour maps, the scene state behind the GUI (selection, fading, colourings,
outcome), `run --view`, and what the HTTP server serves. The real-browser checks are in
tests/test_viewer_browser.py."""

from __future__ import annotations

import json
import math
import shutil
import urllib.error
import urllib.request
from pathlib import Path

import numpy as np
import pytest
from _cli_helpers import RUN_PIPELINE_YAML
from _viewer_helpers import (
    DETECT_H,
    DETECT_W,
    detect_doc,
    frustum_points,
    project_look_at,
    write_detect_input,
)

import gentlegrasp.plugins as plugins_mod
from gentlegrasp._viewer import colors
from gentlegrasp._viewer.geometry import (
    camera_views,
    frustum_boxes,
    gripper_boxes,
    gripper_mesh,
    transform,
)
from gentlegrasp._viewer.scene import FADED
from gentlegrasp._viewer.sources import open_folder
from gentlegrasp._viewer.synthetic import write_synthetic_run
from gentlegrasp.cli import main
from gentlegrasp.errors import UserError
from gentlegrasp.types import GripperSpec
from gentlegrasp.viewer import load_result, point_cloud, serve

CFG = """
backend: {type: fake}
sensor: {type: fake_cam, width: 64, height: 48}
estimator: {type: ground_truth}
scorer: {type: highest}
"""


@pytest.fixture
def run_dir(tmp_path, registry, monkeypatch):
    monkeypatch.setattr(plugins_mod, "_REGISTRY", registry)
    cfg = tmp_path / "c.yaml"
    cfg.write_text(CFG)
    out = tmp_path / "out"
    main(["run", str(cfg), "--out", str(out)])
    return out


@pytest.fixture
def server_of():
    servers = []

    def make(folder):
        s = serve(folder, port=0, block=False)
        servers.append(s)
        return s, s.gentlegrasp

    yield make
    for s in servers:
        s.stop()


def test_point_cloud_is_the_backprojected_depth(run_dir):
    data = load_result(run_dir)
    pts, cols = point_cloud(data.arrays)
    d = data.arrays["depth"]
    assert pts.shape == (np.isfinite(d).sum(), 3) and cols.dtype == np.uint8
    # the fake camera looks straight down from 0.5 m: world z = 0.5 - depth
    assert np.allclose(np.sort(pts[:, 2]), np.sort(0.5 - d[np.isfinite(d)]), atol=1e-5)
    _, c2 = point_cloud(data.arrays, color_by="stiffness_gt")
    assert c2.shape == cols.shape and not np.array_equal(c2, cols)
    with pytest.raises(UserError, match="expected 'rgb', 'stiffness', 'stiffness_gt' or 'error'"):
        point_cloud(data.arrays, color_by="heat")


def test_fingertips_are_at_the_candidates_depth(run_dir):
    """The pads' bottom faces lie at the fingertip level depth_m, back-projected from the
    candidate's pixel with K and T_world_cam (not from pose_world), and the pads' inner faces
    are opening_m apart. The old viewer drew them grasp_depth (20 mm) deeper."""
    data = load_result(run_dir)
    g = data.gripper
    c = data.result["candidates"][0]
    K, T = data.arrays["K"], data.arrays["T_world_cam"]
    z = c["depth_m"]
    p_cam = np.array([(c["col"] - K[0, 2]) / K[0, 0] * z, (c["row"] - K[1, 2]) / K[1, 1] * z, z])
    tip_world = T[:3, :3] @ p_cam + T[:3, 3]
    P = np.asarray(c["pose_world"])
    pads = [b for b in gripper_boxes(c["opening_m"], g) if b.part == "pad"]
    assert len(pads) == 2
    bottoms = []
    for b in pads:
        lo = np.asarray(b.centre) + np.asarray(b.size) / 2 * [0, 0, 1]  # bottom face centre
        bottoms.append(transform(P, lo[None])[0])
    # fake camera straight down: the fingertips' world height is 0.5 - depth_m
    assert [round(p[2], 6) for p in bottoms] == [round(0.5 - z, 6)] * 2
    np.testing.assert_allclose((bottoms[0] + bottoms[1]) / 2, tip_world, atol=1e-3)
    inner = [abs(b.centre[0]) - b.size[0] / 2 for b in pads]
    assert inner == pytest.approx([c["opening_m"] / 2] * 2)
    # the whole gripper stays above the fingertips (nothing below the table)
    V, F = gripper_mesh(c["opening_m"], g)
    assert V[:, 2].max() == pytest.approx(0.0, abs=1e-7) and F.max() == len(V) - 1
    assert {b.part for b in gripper_boxes(0.05, g)} == {"pad", "finger", "palm", "stem"}


def test_every_view_frames_the_cloud(run_dir):
    data = load_result(run_dir)
    pts, _ = point_cloud(data.arrays)
    fov, aspect = math.radians(50), 1.6
    views = camera_views(pts, data.arrays["T_world_cam"], fov=fov, aspect=aspect)
    assert set(views) == {"initial", "top", "side", "sensor"}
    lo, hi = np.percentile(pts, [1, 99], axis=0)
    for name in ("initial", "top", "side"):
        xy, zc = project_look_at(views[name], fov, aspect, pts)
        assert (zc > 0).all(), name
        inside = (np.abs(xy) <= 1).all(axis=1).mean()
        assert inside > 0.97, (name, inside)
        span = xy.max(0) - xy.min(0)  # of 2 per axis
        assert span.max() > 0.8, (name, span)  # fills a good part of the view, not a speck
        np.testing.assert_allclose(views[name].look_at, (lo + hi) / 2, atol=1e-9)
    assert np.allclose(views["sensor"].position, data.arrays["T_world_cam"][:3, 3])


def _tight_slack(view, fov, aspect, pts, panel):
    """(left, right, vertical) room of projected points in the canvas part left of the panel
    (normalised image x in [-1, 1 - 2 panel], y in [-1, 1]); all >= 0: every point in it."""
    xy, zc = project_look_at(view, fov, aspect, pts)
    assert (zc > 0).all()
    return xy[:, 0].min() + 1, 1 - 2 * panel - xy[:, 0].max(), 1 - np.abs(xy[:, 1]).max()


@pytest.mark.parametrize("canvas", [(1000, 700), (1200, 800), (500, 800)])
def test_framed_views_show_the_camera_frustum(tmp_path, server_of, canvas):
    """The frustum (the sensor's pyramid, drawn by default) ran off the top of the canvas on
    load: the framing knew only the cloud's bounds (the apex at image y = 1.07 at 1000 x 700,
    1.31 at 1200 x 800). The end points of its edges, read from the drawn frustum node,
    projected with the cameras the server sends (its initial camera for new pages; the framed,
    top and side views of a canvas), lie in the canvas part left of the GUI panel, and so
    does the cloud; with the frustum switched off the framed view frames the cloud alone."""
    from types import SimpleNamespace

    from gentlegrasp._viewer.scene import VIEW_FOV

    folder = write_synthetic_run(tmp_path / "syn", width=160, height=120, n=2)
    server, h = server_of(folder)
    v = h["view"]
    ends = frustum_points(v.frustum)
    assert len(ends) == 16 and v.frustum.visible
    lo, hi = np.percentile(v.pts, [1, 99], axis=0)
    box = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                    for z in (lo[2], hi[2])])  # fmt: skip
    W, H = canvas
    panel = 350 / W if W >= 576 else 0.0  # the GUI panel: 320 px and margins; none on mobile
    ic = server.initial_camera  # what a new page starts with: framed for 1200 x 800
    first = SimpleNamespace(position=ic.position, look_at=ic.look_at, up=ic.up)
    assert ic.fov == pytest.approx(VIEW_FOV)
    assert min(_tight_slack(first, VIEW_FOV, 1.5, ends, 350 / 1200)) >= 0
    for name in ("initial", "top", "side"):
        view = v.views_for(canvas)[name]
        for pts in (ends, box):
            assert min(_tight_slack(view, VIEW_FOV, W / H, pts, panel)) >= 0, name
    on = v.views_for(canvas)["initial"]
    v.frustum_cb.value = False  # framed on the cloud alone
    view = v.views_for(canvas)["initial"]
    assert not v.frustum.visible and min(_tight_slack(view, VIEW_FOV, W / H, box, panel)) >= 0
    assert view != on and view.look_at[2] < on.look_at[2]  # centred lower, on the cloud
    if W >= 576:  # the wide canvases: there the frustum does not fit then (the old framing)
        assert min(_tight_slack(view, VIEW_FOV, W / H, ends, panel)) < 0
    v.frustum_cb.value = True
    view = v.views_for(canvas)["initial"]
    assert min(_tight_slack(view, VIEW_FOV, W / H, ends, panel)) >= 0


def test_a_page_is_framed_for_its_canvas_even_if_its_first_camera_message_was_missed():
    """viser runs a connect callback on its thread pool after the page's first camera message
    and then that message's camera callbacks: the one the connect callback registers could
    miss it (2 of 7 page loads of the browser test here), leaving the page framed for
    1200 x 800 until its first turn of the camera, which then jumped back to the framed view.
    The page is framed on connect from the camera it reported, once (not again on its next
    message)."""
    import threading
    from types import SimpleNamespace

    from gentlegrasp._viewer.scene import canvases, track_canvases

    callbacks = {"connect": [], "disconnect": []}
    server = SimpleNamespace(
        on_client_connect=lambda fn: callbacks["connect"].append(fn) or fn,
        on_client_disconnect=lambda fn: callbacks["disconnect"].append(fn) or fn,
    )
    framed = []
    server._gentlegrasp_view = SimpleNamespace(
        lock=threading.RLock(), set_view=lambda which, clients: framed.append((which, clients))
    )
    track_canvases(server)
    registered = []
    cam = SimpleNamespace(image_width=1000, image_height=700, on_update=registered.append)
    client = SimpleNamespace(client_id=3, camera=cam)
    callbacks["connect"][0](client)  # the first message's camera callbacks have run already
    assert framed == [("framed", [client])] and canvases(server) == {3: (1000, 700)}
    registered[0](SimpleNamespace(image_width=640, image_height=480))  # the user turning it
    assert framed == [("framed", [client])] and canvases(server) == {3: (1000, 700)}
    callbacks["disconnect"][0](client)
    assert canvases(server) == {}


def _rot_wxyz(q: np.ndarray) -> np.ndarray:
    """(3, 3) rotation of a unit quaternion (w, x, y, z), textbook formula."""
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def test_frustum_boxes_are_the_edges_of_the_camera_pyramid():
    fov, aspect, scale, t = math.radians(58.0), 4 / 3, 0.08, 0.002
    pos, quat, size = frustum_boxes(fov, aspect, scale, t)
    assert pos.shape == (8, 3) and quat.shape == (8, 4) and size.shape == (8, 3)
    # each box is a segment along its own z: its two end points
    ends = []
    for c, q, sz in zip(pos, quat, size, strict=True):
        assert sz[0] == pytest.approx(t) and sz[1] == pytest.approx(t)
        axis = _rot_wxyz(q.astype(float)) @ np.array([0.0, 0.0, sz[2] / 2])
        ends.append({tuple(np.round(c - axis, 6)), tuple(np.round(c + axis, 6))})
    # the pyramid, independently: image plane at depth d, corners (+-w, +-h, d) with
    # h / d = tan(fov / 2), w / h = aspect, its volume (4 w h d / 3) = 4 scale^3
    hd = math.tan(fov / 2)
    d = (3 * scale**3 / (aspect * hd * hd)) ** (1 / 3)
    h, w = hd * d, hd * d * aspect
    corners = [(-w, -h, d), (w, -h, d), (w, h, d), (-w, h, d)]
    want = [{(0.0, 0.0, 0.0), c} for c in corners] + [
        {corners[k], corners[(k + 1) % 4]} for k in range(4)
    ]
    rounded = [{tuple(np.round(np.asarray(p), 6)) for p in e} for e in want]
    for e in rounded:
        assert any(
            all(min(np.abs(np.subtract(p, g)).max() for g in got) < 1e-5 for p in e) for got in ends
        ), e


def test_colour_maps_match_matplotlib_viridis_and_plasma():
    # reference values: matplotlib 3.x viridis / plasma, x 255
    assert tuple(colors.apply(colors.VIRIDIS, 0.0)) == (68, 1, 84)
    assert np.abs(colors.apply(colors.VIRIDIS, 0.5).astype(int) - (33, 145, 140)).max() <= 1
    assert np.abs(colors.apply(colors.VIRIDIS, 1.0).astype(int) - (253, 231, 37)).max() <= 1
    assert np.abs(colors.apply(colors.PLASMA, 1.0).astype(int) - (240, 249, 33)).max() <= 1
    assert tuple(colors.apply(colors.VIRIDIS, np.nan)) == colors.NO_VALUE
    bar = colors.colour_bar(colors.VIRIDIS, width=64)
    assert bar.shape == (14, 64, 3) and (bar[0, 0] != bar[0, -1]).any()


def test_selection_highlights_one_and_fades_the_others(tmp_path, server_of):
    folder = write_synthetic_run(tmp_path / "syn", width=160, height=120, n=6)
    _, h = server_of(folder)
    v = h["view"]
    others, sel = v.batches  # two batched meshes: every candidate's boxes, the selected's
    assert len(v.entries) == 6 and h["rank"].max == 5 and len(h["grasps"]) == 6
    n_box = len(gripper_boxes(0.05, GripperSpec()))
    assert v.box_owner.tolist() == [i for i in range(6) for _ in range(n_box)]
    assert len(others.batched_positions) == 6 * n_box and len(sel.batched_positions) == n_box

    def opacities():
        """Per candidate: the opacity its boxes are drawn with (all boxes agree)."""
        o = v.box_opacities()
        per = [sorted(set(o[v.box_owner == i].tolist())) for i in range(6)]
        assert all(len(x) == 1 for x in per), per
        return [x[0] for x in per]

    def selected_pose():
        return np.asarray(sel.batched_positions).copy()

    assert opacities() == pytest.approx([1.0] + [FADED] * 5)
    assert [g.opacity for g in h["grasps"]] == pytest.approx(opacities())
    pose0 = selected_pose()
    assert "success** yes" in h["outcome"].content and "l_c** 81.00 mm" in h["outcome"].content
    h["rank"].value = 3
    assert opacities() == pytest.approx([FADED] * 3 + [1.0] + [FADED] * 2)
    # the opaque copy moved to candidate 3's boxes (its pads are at candidate 3's pose)
    np.testing.assert_allclose(
        selected_pose(), np.asarray(others.batched_positions)[v.box_owner == 3]
    )
    assert not np.allclose(selected_pose(), pose0)
    assert h["pick"].value.startswith("#3:") and "rank 3" in h["info"].content
    assert "not executed" in h["outcome"].content  # only rank 0 was executed
    h["only"].value = True
    assert opacities() == [0.0, 0.0, 0.0, 1.0, 0.0, 0.0]
    assert [g.visible for g in h["grasps"]] == [False, False, False, True, False, False]
    h["pick"].value = h["pick"].options[1]  # the dropdown drives the same selection
    assert h["rank"].value == 1 and opacities() == [0.0, 1.0, 0.0, 0.0, 0.0, 0.0]
    h["only"].value = False
    assert opacities() == pytest.approx([FADED, 1.0] + [FADED] * 4)
    # colourings: each changes the cloud's colours; the panel's 2D maps are shown
    seen = []
    for mode in ("rgb", "stiffness", "stiffness_gt", "error"):
        h["colour"].value = mode
        seen.append(h["cloud"].colors.copy())
    assert all(not np.array_equal(a, b) for i, a in enumerate(seen) for b in seen[i + 1 :])
    # the 2D maps are sent only once asked for, then follow the selection
    assert not any(m.visible for m in v.maps.values())
    v.maps_cb.value = True
    assert all(m.visible for m in v.maps.values())
    before = v.maps["stiffness"].image.copy()
    h["rank"].value = 4  # the pads drawn on the maps move with the selection
    assert not np.array_equal(before, v.maps["stiffness"].image)
    assert "viridis" in v.stiff_legend.content and "plasma" in v.score_legend.content


def _copy_run(src, dst, label, shift=0.0):
    dst.mkdir(parents=True)
    r = json.loads((src / "result.json").read_text())
    r["scorer"] = label
    for c in r["candidates"]:
        c["score"] += shift
    (dst / "result.json").write_text(json.dumps(r))
    return dst


def _two_scene_collection(tmp_path: Path) -> Path:
    """Scene A: two scorers (fge, ours with scores + 0.5) sharing one frame; B: a plain run."""
    syn = write_synthetic_run(tmp_path / "syn", width=96, height=72, n=4)
    ev = tmp_path / "eval"
    for lab, shift in (("fge", 0.0), ("ours", 0.5)):
        _copy_run(syn, ev / "A" / lab, lab, shift)
    shutil.copy(syn / "frame.npz", ev / "A" / "frame.npz")
    shutil.copytree(syn, ev / "B")
    return ev


def test_collection_scene_picker_and_scorers_side_by_side(tmp_path, server_of):
    ev = _two_scene_collection(tmp_path)
    (ev / "notes").mkdir()  # not a scene: ignored
    col = open_folder(ev)
    assert col.kind == "collection" and col.names == ["A", "B"]
    _, h = server_of(ev)
    v = h["view"]
    assert v.scene_dd.options == ("A", "B")
    assert v.scorer_dd.options[1:] == ("fge", "ours")
    assert len(v.entries) == 2 and [e["label"] for e in v.entries] == ["fge", "ours"]
    assert len({tuple(e["colour"]) for e in v.entries}) == 2  # one colour per scorer
    v.scorer_dd.value = "ours"
    assert len(v.entries) == 4 and v.entries[0]["c"]["score"] == pytest.approx(1.5)
    v.scene_dd.value = "B"
    assert v.scene.name == "B" and len(v.entries) == 4


def test_a_new_page_gets_the_scene_before_the_panel(tmp_path, server_of):
    """viser sends a page that connects its buffered messages in the order they were queued:
    the 3D scene's (cloud, frustum, camera, grippers) all come before the first of the panel's,
    so the scene's first frame does not wait for the panel on a cold load (docs/viewer.md)."""
    server, h = server_of(write_synthetic_run(tmp_path / "syn", width=160, height=120, n=4))
    buf = server._websock_server._broadcast_buffer  # what a page connecting now is sent
    msgs = [m for _, m in sorted(buf.message_from_id.items())]
    kinds = [type(m).__name__ for m in msgs]
    scene = [
        i
        for i, m in enumerate(msgs)
        if str(getattr(m, "name", "")).startswith(("/cloud", "/camera", "/grasps"))
        or kinds[i].startswith("SetCamera")
    ]
    panel = [i for i, k in enumerate(kinds) if k.startswith("Gui") and "Panel" not in k]
    assert {"PointCloudMessage", "BatchedMeshesMessage", "SetCameraPositionMessage"} <= {
        kinds[i] for i in scene
    }
    assert {"GuiFolderMessage", "GuiSliderMessage", "GuiHtmlMessage"} <= {kinds[i] for i in panel}
    assert max(scene) < min(panel), [kinds[i] for i in range(min(panel), max(scene) + 1)]
    # the widgets are created with the scene's values: none is re-sent on the first page
    assert not [
        m.updates
        for m in msgs
        if kinds[msgs.index(m)] == "GuiUpdateMessage" and set(m.updates) - {"_data"}
    ]
    v = h["view"]
    assert v.rank.max == 3 and v.rank.value == 0 and v.pick.value.startswith("#0:")
    assert "rank 0" in v.info.content and "success** yes" in v.outcome.content


def test_the_camera_buttons_move_the_camera_under_the_view_lock(tmp_path, server_of):
    """The Camera buttons (framed / top / side / sensor) call ``set_view`` holding
    ``view.lock``, as every other caller does (a scene switch, under the lock, replaces the
    views it reads): while another thread holds the lock, a click waits for it (review 11:
    it ran at once)."""
    import threading
    from types import SimpleNamespace

    from viser import GuiEvent

    _, h = server_of(write_synthetic_run(tmp_path / "syn", width=64, height=48, n=2))
    v = h["view"]
    calls, called = [], threading.Event()

    def spy(which, clients=None):
        calls.append(which)
        called.set()

    v.set_view = spy  # the button's callback looks it up on the view
    event = GuiEvent(client=None, client_id=None, target=SimpleNamespace(value="top"))
    click = threading.Thread(target=lambda: [cb(event) for cb in v.view_btn._impl.update_cb])
    with v.lock:
        click.start()
        assert not called.wait(0.5), "the click moved the camera without the view's lock"
    assert called.wait(10) and calls == ["top"]
    click.join(10)


def test_a_scene_switch_keeps_the_view_settings_and_resets_density_and_scorer(tmp_path, server_of):
    ev = _two_scene_collection(tmp_path)
    _, h = server_of(ev)
    v = h["view"]
    all_scorers = v.scorer_dd.value
    assert all_scorers == v.scorer_dd.options[0] and len(v.entries) == 2
    v.colour.value = "stiffness"
    v.psize.value = 2.0
    v.frustum_cb.value = False
    v.density.value = "every 2nd pixel"
    v.scorer_dd.value = "ours"
    v.rank.value = 2
    assert len(v.pts) == 36 * 48 and len(v.entries) == 4 and v.selected == 2
    v.scene_dd.value = "B"
    assert v.scene.name == "B"
    # kept: the colouring (the cloud in it), the point size, the frustum switched off
    assert v.colour.value == "stiffness"
    pts, cols = point_cloud(v.scene.arrays, color_by="stiffness")  # every pixel (96 x 72)
    np.testing.assert_array_equal(v.pts, pts)  # (viser keeps them as float16)
    assert len(v.cloud.points) == len(pts)
    np.testing.assert_array_equal(v.cloud.colors, cols)
    size2 = v.cloud.point_size
    v.psize.value = 1.0
    assert v.cloud.point_size == pytest.approx(size2 / 2)
    assert v.frustum_cb.value is False and v.frustum.visible is False
    # reset: the density to the default, the scorer to the scene's first, the selection to 0
    assert v.density.value == v.density.options[0] == "every pixel"
    assert v.scorer_dd.options == (v.scorer_dd.value,) and v.scorer_dd.visible is False
    assert len(v.entries) == 4 and v.rank.value == 0 and v.pick.value.startswith("#0:")
    assert v.rank.max == 3 and "rank 0" in v.info.content
    assert v.box_opacities()[v.box_owner == 0].tolist() == [1.0] * int((v.box_owner == 0).sum())
    v.scene_dd.value = "A"
    assert v.scorer_dd.value == all_scorers and v.scorer_dd.visible is True
    assert len(v.entries) == 2 and "each scorer's pick" in v.score_legend.content


def test_a_scene_that_cannot_be_opened_leaves_the_panel_usable(tmp_path):
    from gentlegrasp._viewer.sources import Collection
    from gentlegrasp.viewer import build_scene, start_server

    good = open_folder(write_synthetic_run(tmp_path / "syn", width=96, height=72, n=3))

    def bad():
        raise UserError("bad/frame.npz: not a frame")

    col = Collection(
        "collection",
        tmp_path,
        ["bad", "good"],
        {"bad": bad, "good": lambda: good.scene(good.names[0])},
    )
    server, _ = start_server("127.0.0.1", 0)
    try:
        v = build_scene(server, col)["view"]
        assert v.scene is None and v.cloud is None and v.entries == []
        assert "cannot show bad" in v.note.content and "not a frame" in v.note.content
        v.frustum_cb.value = False  # the widgets work with nothing drawn
        v.colour.value = "rgb"
        v.scene_dd.value = "good"
        assert v.scene is not None and len(v.entries) == 3 and v.cloud is not None
        assert v.frustum.visible is False and "rank 0" in v.info.content
        assert "cannot show" not in v.note.content
        # picking the broken scene again keeps the good one on screen and in the dropdown
        shown = v.scene
        v.scene_dd.value = "bad"
        assert v.scene is shown and v.scene_dd.value == "good"
        assert "cannot show bad" in v.note.content and "still shown: good" in v.note.content
    finally:
        server.stop()


def test_demo_output_opens_as_its_scenes(tmp_path):
    from gentlegrasp._viewer.layout import write_scene_folder
    from gentlegrasp.types import CameraIntrinsics, Frame, GraspCandidate

    K = CameraIntrinsics.from_fov(32, 24, 60.0, 45.0)
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])
    T[2, 3] = 0.5
    frame = Frame(
        rgb=np.zeros((24, 32, 3), np.uint8),
        depth=np.full((24, 32), 0.5, np.float32),
        intrinsics=K,
        T_world_cam=T,
    )
    c = GraspCandidate(12, 16, 0.0, 0.05, 0.48, 0.7, pose_world=np.eye(4))
    out = tmp_path / "demo"
    out.mkdir()
    (out / "demo.json").write_text('{"format": "gentlegrasp.demo/1"}')
    with pytest.raises(UserError, match="no scenes/ folder"):
        open_folder(out)
    write_scene_folder(out / "scenes" / "mug-p0", frame, None, {"ours": ([c], None),
                       "fge": ([], None)}, GripperSpec())  # fmt: skip
    col = open_folder(out)
    sc = col.scene("mug-p0")
    assert col.kind == "demo" and set(sc.picks) == {"ours", "fge"}
    assert sc.picks["ours"].result["candidates"][0]["score"] == 0.7


def test_detect_output_with_and_without_the_depth_file(tmp_path):
    import cv2

    src, out = write_detect_input(tmp_path)
    cv2.imwrite(str(out / "grasps.png"), np.full((DETECT_H, DETECT_W, 3), 99, np.uint8))
    doc = detect_doc(src, "fge", pose_world=np.eye(4).tolist())
    (out / "candidates.json").write_text(json.dumps(doc))
    sc = open_folder(out).scene("detect")
    assert sc.arrays["depth"][12, 15] == pytest.approx(0.45) and "depth from" in sc.note
    assert (sc.arrays["rgb"] == 99).all()
    # no camera pose in a detect output: seen from straight above, the table (0.5 m) at z = 0,
    # the candidate posed from its pixel, angle and depth in that world, approaching downwards
    T = sc.arrays["T_world_cam"]
    np.testing.assert_allclose(T[:3, 2], [0, 0, -1], atol=1e-12)
    assert T[2, 3] == pytest.approx(0.5)
    P = np.asarray(sc.picks["fge"].result["candidates"][0]["pose_world"])
    want = [(15 - 15.5) / 30 * 0.47, -(12 - 11.5) / 30 * 0.47, 0.5 - 0.47]
    np.testing.assert_allclose(P[:3, 3], want, atol=1e-9)
    np.testing.assert_allclose(P[:3, 2], [0, 0, -1], atol=1e-12)
    np.testing.assert_allclose(P[:3, 0], [1, 0, 0], atol=1e-12)  # angle 0: along image +x
    src.unlink()  # the input is gone: an image plane at the candidates' depth
    sc = open_folder(out).scene("detect")
    assert np.allclose(sc.arrays["depth"], 0.47) and "image plane" in sc.note
    doc["format"] = "nope"
    (out / "candidates.json").write_text(json.dumps(doc))
    with pytest.raises(UserError, match="candidates.json: not a gentlegrasp detect output"):
        open_folder(out)


@pytest.mark.parametrize("fmt", ["npy", "tiff", "int_npy", "height8"])
def test_detect_output_of_any_depth_format_has_its_point_cloud(tmp_path, fmt):
    """`view` re-reads a detect output's depth with read_depth and the scale options detect
    recorded: .npy / float TIFF (metres), an integer .npy with --depth-scale and an 8-bit
    height map (--height-scale / --camera-height), not only 16-bit PNGs."""
    import cv2
    from click.testing import CliRunner

    from gentlegrasp.depthio import read_depth
    from gentlegrasp_fge._detect import detect_command

    mm = cv2.imread(str(Path(__file__).parent / "data" / "real" / "depth_000.png"), -1)
    metres = np.where(mm > 0, mm.astype(np.float32) / 1000, np.nan).astype(np.float32)
    extra: list = []
    if fmt == "npy":
        src = tmp_path / "d.npy"
        np.save(src, metres)
    elif fmt == "tiff":
        src = tmp_path / "d.tiff"
        assert cv2.imwrite(str(src), np.nan_to_num(metres, nan=0.0))
    elif fmt == "int_npy":
        src = tmp_path / "d_tenth_mm.npy"
        np.save(src, mm.astype(np.int32) * 10)
        extra = ["--depth-scale", 0.0001]
    else:
        src = tmp_path / "h8.png"
        top = float(np.nanmin(metres))
        assert cv2.imwrite(str(src), np.clip((0.65 - np.nan_to_num(metres, nan=0.65)) / 0.002,
                                             0, 255).astype(np.uint8))  # fmt: skip
        extra = ["--height-scale", 0.002, "--camera-height", 0.65]
        assert top > 0
    out = tmp_path / "det"
    r = CliRunner().invoke(
        detect_command,
        [str(a) for a in ["--depth", src, "--px-per-m", 400, *extra, "--out", out]],
    )
    assert r.exit_code == 0, r.output + repr(r.exception)
    sc = open_folder(out).scene("detect")
    assert sc.note.startswith(f"depth from {src}"), sc.note
    opts = {"depth_scale": 0.0001} if fmt == "int_npy" else {}
    if fmt == "height8":
        opts = {"height_scale": 0.002, "camera_height": 0.65}
    want, _ = read_depth(src, **opts)
    np.testing.assert_array_equal(sc.arrays["depth"], want)
    assert np.nanmax(want) - np.nanmin(want) > 0.05  # not a flat plane
    # an output written before detect recorded depth_read: the scales come from depth_kind
    doc = json.loads((out / "candidates.json").read_text())
    del doc["depth_read"], doc["depth_stat"]  # (neither recorded: no changed-input check)
    (out / "candidates.json").write_text(json.dumps(doc))
    np.testing.assert_array_equal(open_folder(out).scene("detect").arrays["depth"], want)
    # an unreadable input now: the flat plane, saying why
    src.write_bytes(b"not a depth image")
    sc = open_folder(out).scene("detect")
    assert "cannot be read again" in sc.note and "image plane" in sc.note, sc.note


def _write_evaluation(root, *, with_frame=True):
    """A hand-made evaluation folder (the layout of gentlegrasp.evaluation._runner): scene 0
    with its frame (npz) and two scorers' attempts, scene 1 without a frame."""
    sd = root / "scenes"
    sd.mkdir(parents=True)
    (root / "manifest.json").write_text(json.dumps({"format": "gentlegrasp.evaluate/1"}))
    H, W, fx = 40, 48, 50.0
    depth = np.full((H, W), 0.6, np.float32)
    depth[10:30, 12:36] = 0.5
    seg = (depth < 0.55).astype(np.int32)
    if with_frame:
        np.savez_compressed(
            sd / "000000.npz", depth=depth, fx=np.float64(fx), segmentation=seg,
            stiffness_gt=seg * 0.7, est__blind=np.zeros((H, W), np.float32),
            est__pix2stiffness=seg * 0.6,
        )  # fmt: skip

    def attempt(scorer, row, col, ang, d, success):
        return {
            "scene": 0, "scorer": scorer, "estimator": "pix2stiffness", "attempt": 0,
            "item": "snack_box", "success": success, "reason": "ok" if success else "dropped",
            "l_c_mm": 60.0, "l_g_mm": 55.5, "deformation_rate_pct": 7.5, "slip_close_mm": 0.4,
            "slip_lift_mm": 1.5, "slipped": False, "dropped": not success,
            "mean_of_stiffness": 0.6,
            "grasp": {"row": row, "col": col, "angle_deg": ang, "opening_mm": 90.0,
                      "depth_m": d, "score": 0.5},
        }  # fmt: skip

    scene0 = {
        "scene": 0,
        "items": ["snack_box"],
        "attempts": [
            attempt("fge", 20, 24, 90.0, 0.52, True),
            attempt("eq8", 18, 20, 0.0, 0.52, False),
        ],
    }
    scene1 = {"scene": 1, "items": ["tea_box"], "attempts": [
        attempt("fge", 5, 6, 45.0, 0.4, True), {**attempt("eq8", 0, 0, 0, 0.4, False),
                                               "grasp": None},
        attempt("fge", 30, 40, 0.0, 0.45, False)]}  # fmt: skip
    (sd / "000000.json").write_text(json.dumps(scene0))
    (sd / "000001.json").write_text(json.dumps(scene1))
    return H, W, fx


def test_evaluation_folder_opens_scenes_attempts_and_outcomes(tmp_path, server_of):
    ev = tmp_path / "eval"
    H, W, fx = _write_evaluation(ev)
    col = open_folder(ev)
    assert col.kind == "evaluation" and col.names == ["000000 (frame)", "000001"]
    sc = col.scene("000000 (frame)")
    assert list(sc.picks) == ["fge / pix2stiffness", "eq8 / pix2stiffness"]
    assert (
        "snack_box" in sc.note
        and "estimated stiffness shown: pix2stiffness (also kept: blind)" in sc.note
    )
    np.testing.assert_allclose(sc.arrays["stiffness"], (sc.arrays["segmentation"] > 0) * 0.6)
    o = sc.picks["eq8 / pix2stiffness"].result["outcomes"][0]
    assert o["success"] is False and o["l_c_m"] == pytest.approx(0.060)
    assert o["slip_lift_m"] == pytest.approx(0.0015) and o["reason"] == "dropped"
    # the fge grasp at pixel (20, 24), depth 0.52 m: the camera looks down from the table's
    # depth (0.6 m, its 99th percentile), principal point at the image centre
    c = sc.picks["fge / pix2stiffness"].result["candidates"][0]
    P = np.asarray(c["pose_world"])
    cx, cy = (W - 1) / 2, (H - 1) / 2
    want = [(24 - cx) / fx * 0.52, -(20 - cy) / fx * 0.52, 0.6 - 0.52]
    np.testing.assert_allclose(P[:3, 3], want, atol=1e-6)
    # angle 90 deg: closing along image +y, i.e. world -y (the camera's y points to world -y)
    np.testing.assert_allclose(P[:3, 0], [0, -1, 0], atol=1e-9)
    assert c["opening_m"] == pytest.approx(0.09)
    # scene 1 has no frame: a flat plane 2 cm below its grasp; the attempt without a grasp
    # (none found) is left out
    s1 = col.scene("000001")
    assert "no frame was kept" in s1.note and list(s1.picks) == ["fge / pix2stiffness"]
    c1 = s1.picks["fge / pix2stiffness"].result["candidates"]
    assert [(c["row"], c["col"]) for c in c1] == [(5, 6), (30, 40)]  # its attempts, in order
    # the plane lies 2 cm below the grasps' median depth (0.425 m)
    assert np.asarray(c1[0]["pose_world"])[2, 3] == pytest.approx(0.02 + 0.425 - 0.4)
    # served: both scorers' picks side by side, each with its outcome
    _, h = server_of(ev)
    v = h["view"]
    assert [e["label"] for e in v.entries] == ["fge / pix2stiffness", "eq8 / pix2stiffness"]
    h["rank"].value = 1
    assert "**success** no (reason: dropped)" in h["outcome"].content
    v.scene_dd.value = "000001"
    assert "no frame was kept" in v.note.content and "attempts in order" in v.note.content
    assert len(v.entries) == 2  # one scorer: its two attempts as ranks, each with its outcome
    assert "**success** yes" in h["outcome"].content
    h["rank"].value = 1
    assert "**success** no (reason: dropped)" in h["outcome"].content


def test_evaluation_folder_errors_name_the_file(tmp_path):
    ev = tmp_path / "eval"
    _write_evaluation(ev)
    (ev / "manifest.json").write_text(json.dumps({"format": "other/1"}))
    with pytest.raises(UserError, match=r"manifest.json: not an evaluation manifest"):
        open_folder(ev)
    (ev / "manifest.json").write_text(json.dumps({"format": "gentlegrasp.evaluate/1"}))
    bad = json.loads((ev / "scenes" / "000000.json").read_text())
    del bad["attempts"][0]["grasp"]["row"]
    (ev / "scenes" / "000000.json").write_text(json.dumps(bad))
    with pytest.raises(UserError, match=r"000000.json: attempts\[0\].grasp: expected row"):
        open_folder(ev)


def test_unknown_folder_names_the_layouts(tmp_path):
    with pytest.raises(
        UserError, match="no result.json found.*`demo`.*`detect`.*`evaluate grasps`"
    ):
        open_folder(tmp_path)


def test_http_serves_no_file_of_the_folder_or_outside_it(run_dir, tmp_path, server_of):
    secret = "gentlegrasp-secret-4711"
    (run_dir / "notes.txt").write_text(secret)
    (tmp_path / "outside.txt").write_text(secret)
    server, _ = server_of(run_dir)
    base = f"http://127.0.0.1:{server.get_port()}"
    for path in ("/result.json", "/notes.txt", "/../outside.txt", "/%2e%2e/outside.txt",
                 "/..%2f..%2f..%2fetc%2fpasswd", "/../../../../etc/passwd",
                 f"/{tmp_path}/outside.txt"):  # fmt: skip
        try:
            body = urllib.request.urlopen(base + path, timeout=10).read()
        except urllib.error.HTTPError as e:
            body = e.read()
        assert secret.encode() not in body and b"root:x:0:0" not in body, path
        assert b'"gentlegrasp.result/1"' not in body, path


def test_run_view_serves_each_stage_then_the_result(tmp_path, registry, monkeypatch, capsys):
    monkeypatch.setattr(plugins_mod, "_REGISTRY", registry)
    import gentlegrasp._viewer.live as live_mod
    import gentlegrasp.viewer as viewer_mod

    seen: list[tuple[str, int, int]] = []
    real = live_mod.LiveView.observe

    def spy(self, step, value):
        real(self, step, value)
        v = self.view
        seen.append((step, 0 if v is None else len(v.pts), 0 if v is None else len(v.entries)))

    got = {}

    def stop(server):  # instead of blocking until Ctrl-C
        got["handles"] = server.gentlegrasp
        server.stop()

    monkeypatch.setattr(live_mod.LiveView, "observe", spy)
    monkeypatch.setattr(viewer_mod, "wait_forever", stop)
    cfg = tmp_path / "c.yaml"
    cfg.write_text(CFG)
    main(["run", str(cfg), "--out", str(tmp_path / "out"), "--view", "--view-port", "0"])
    steps = [s for s, _, _ in seen]
    assert steps == ["reset", "capture", "preprocess", "estimate", "score", "execute"]
    by = {s: (n, k) for s, n, k in seen}
    assert by["reset"] == (0, 0) and by["capture"][0] > 0 and by["capture"][1] == 0
    assert by["score"][1] == 1  # the candidates appear when the scorer finishes
    v = got["handles"]["view"]
    assert v.col.kind == "run" and "success** yes" in v.outcome.content
    assert "http://127.0.0.1:" in capsys.readouterr().out


def test_view_opens_a_real_demo_output(tmp_path, server_of):
    from gentlegrasp.demo import run_demo

    cfg = tmp_path / "demo.yaml"
    cfg.write_text(RUN_PIPELINE_YAML)
    out = tmp_path / "out"
    res = run_demo(out=out, config=cfg, items=["vitamin_bottle"], echo=lambda _s: None)
    assert res["items"][0]["scene_folder"] == "scenes/vitamin_bottle-p0"
    _, h = server_of(out)
    v = h["view"]
    assert v.col.kind == "demo" and v.col.names == ["vitamin_bottle-p0"]
    assert [e["label"] for e in v.entries] == ["fge", "ours"]  # side by side, by folder name
    for e in v.entries:  # each scorer's pick is the grasp demo.json reports
        want = res["items"][0]["scorers"][e["label"]]["grasp"]
        assert (e["c"]["row"], e["c"]["col"]) == (want["row"], want["col"])
    ours = res["items"][0]["scorers"]["ours"]["outcome"]
    h["rank"].value = 1
    assert f"**success** {'yes' if ours['success'] else 'no'}" in h["outcome"].content


def test_large_frames_draw_every_third_pixel_by_default(tmp_path, server_of):
    from gentlegrasp._viewer.scene import MAX_DISPLAY_POINTS, display_stride

    assert MAX_DISPLAY_POINTS == 50_000
    # 640 x 480: every 2nd pixel would be 76 800 points; every 3rd is 160 x 214 = 34 240
    assert display_stride((480, 640)) == 3 and display_stride((200, 250)) == 1
    assert display_stride((240, 320)) == 2  # 120 x 160 = 19 200 (all: 76 800)
    assert display_stride((1080, 1920)) == 7  # 155 x 275 = 42 625 (every 6th: 57 600)
    _, h = server_of(write_synthetic_run(tmp_path / "big", width=640, height=480, n=2))
    v = h["view"]
    assert len(v.pts) == 160 * 214 and v.density.value == "every 3rd pixel"
    size3 = v.cloud.point_size
    v.density.value = "every pixel"
    assert len(v.pts) == 480 * 640 == len(v.cloud.points) == len(v.cloud.colors)
    assert v.cloud.point_size == pytest.approx(size3 / 3)


def test_panel_text_is_escaped_html_of_the_markdown_subset():
    from gentlegrasp._viewer.text import markdown_html

    got = markdown_html("**success** yes  \n`a<b>&c` and <script>x</script> **b**")
    body = got[got.index(">") + 1 : got.rindex("</div>")]
    assert body == (
        "<b>success</b> yes<br><code>a&lt;b&gt;&amp;c</code> and "
        "&lt;script&gt;x&lt;/script&gt; <b>b</b>"
    )
    # bold markers inside code stay literal; an unpaired marker is text
    assert "<b>" not in markdown_html("`**x**`") and "**" in markdown_html("`**x**`")
    assert markdown_html("a ** b").count("<b>") == 0


def test_panel_texts_are_sent_as_html(tmp_path, server_of):
    folder = write_synthetic_run(tmp_path / "syn", width=160, height=120, n=3)
    _, h = server_of(folder)
    v = h["view"]
    assert "**success** yes" in v.outcome.content  # what the viewer wrote (markdown subset)
    shown = v.outcome.handle.content  # what the browser gets: viser's HTML element
    assert "<b>success</b> yes" in shown and "**" not in shown
    h["rank"].value = 1
    assert "<b>outcome</b>: not executed" in v.outcome.handle.content
