"""Review 25 (the viewer as its users see it): `run --view` keeps what the user set across
stages and when OUT is shown (D1), says it waits for `score` before scoring (D2), names OUT and
the scorer while it runs (D10); the scorer's info lists every number, the pool score first
(D3); the legend's background clause (D4); *2D maps* disabled without a map (D5); one candidate
in plasma's top colour with no degenerate range (D6); side by side, every pick opaque (D9); the
*sensor* view with the sensor's own field of view (D7). Server-side state: what the server
sends to the page (widget values, opacities, camera fields), no browser."""

from __future__ import annotations

import contextlib
import json
import math
from types import SimpleNamespace

import numpy as np
import pytest
import test_viewer_panel_numbers
from _viewer_helpers import DETECT_H, DETECT_W, detect_doc, write_detect_input
from test_viewer import CFG  # the fake-world run config (one candidate)

import gentlegrasp.plugins as plugins_mod
from gentlegrasp._viewer import colors
from gentlegrasp._viewer.sources import open_folder
from gentlegrasp._viewer.synthetic import write_synthetic_run
from gentlegrasp.cli import main
from gentlegrasp.viewer import build_scene

served = test_viewer_panel_numbers.served  # the fixture: serve(folder) -> its view


def _run_view(tmp_path, registry, monkeypatch, act, moves=None):
    """`run CFG --view` with ``act(live, step)`` called after each observed stage; returns
    the view shown at the end (after OUT) and OUT; ``moves`` collects the views set."""
    import gentlegrasp._viewer.live as live_mod
    import gentlegrasp._viewer.scene as scene_mod
    import gentlegrasp.viewer as viewer_mod

    monkeypatch.setattr(plugins_mod, "_REGISTRY", registry)
    moves = [] if moves is None else moves
    real_set_view = scene_mod.SceneView.set_view

    def set_view(self, which, clients=None):
        moves.append(which)
        real_set_view(self, which, clients)

    real = live_mod.LiveView.observe

    def spy(self, step, value):
        real(self, step, value)
        act(self, step)

    got = {}

    def stop(server):
        got["view"] = server.gentlegrasp["view"]
        server.stop()

    monkeypatch.setattr(scene_mod.SceneView, "set_view", set_view)
    monkeypatch.setattr(live_mod.LiveView, "observe", spy)
    monkeypatch.setattr(viewer_mod, "wait_forever", stop)
    cfg = tmp_path / "c.yaml"
    cfg.write_text(CFG)
    out = tmp_path / "out"
    main(["run", str(cfg), "--out", str(out), "--view", "--view-port", "0"])
    return got["view"], out


def test_run_view_keeps_what_the_user_set_across_stages(tmp_path, registry, monkeypatch):
    """D1: set after `estimate` (colour, point size, density, show selected only, a camera
    button), kept at `score`, `execute` and when OUT is shown; the cameras are not moved
    again (only the first stage frames them)."""
    seen = {}

    def act(live, step):
        v = live.view
        if step == "capture":
            seen["first_moves"] = len(moves_ref)
        if step == "estimate":
            v.colour.value = "stiffness"
            v.psize.value = 2.5
            v.density.value = "every 2nd pixel"
            v.only.value = True
            seen["after_estimate"] = len(moves_ref)
        if step in ("score", "execute"):
            seen[step] = (v.colour_mode, v.colour.value, v.psize.value, v.point_scale,
                          v.stride, v.density.value, v.only_selected, v.only.value)  # fmt: skip

    moves_ref: list[str] = []
    v, _ = _run_view(tmp_path, registry, monkeypatch, act, moves_ref)
    want = ("stiffness", "stiffness", 2.5, 2.5, 2, "every 2nd pixel", True, True)
    assert seen["score"] == want and seen["execute"] == want
    end = (v.colour_mode, v.colour.value, v.psize.value, v.point_scale, v.stride,
           v.density.value, v.only_selected, v.only.value)  # fmt: skip
    assert end == want and v.col.kind == "run"  # OUT is shown, with the user's settings
    assert v.cloud.point_size == pytest.approx(v.base_size * 2 * 2.5)
    assert v.ok.shape == (24, 32)  # every 2nd pixel of 64 x 48
    # no camera move after the capture stage framed it (before: "framed" at every stage)
    assert moves_ref[seen["first_moves"] :] == []


def test_replace_keeps_rank_scorer_and_settings_but_a_scene_switch_resets_density(tmp_path, served):
    """D1: SceneView.replace (a stage of `run --view`, then OUT) keeps the selected rank;
    `view`'s scene switch still resets the density and rank, as documented."""
    run = write_synthetic_run(tmp_path / "run", width=96, height=72, n=6)
    v = served(run)
    v.rank.value = 3
    v.colour.value = "error"
    v.density.value = "every 3rd pixel"
    build_scene(v.server, open_folder(run), keep=True)
    assert v.server.gentlegrasp["view"] is v
    assert (v.selected, v.rank.value, v.colour.value, v.stride) == (3, 3, "error", 3)
    assert v.pick.value.startswith("#3:") and v.density.value == "every 3rd pixel"
    assert v.box_opacities()[v.box_owner == 3].min() == 1.0
    v.load_scene(v.col.names[0])  # `view`: a scene switch
    assert (v.selected, v.stride, v.colour_mode) == (0, 1, "error")


def test_run_view_waits_for_score_and_names_out_and_the_scorer(tmp_path, registry, monkeypatch):
    """D2: before `score` the panel says it waits for it (not "no grasp candidate was
    found"); D10: the Data line names OUT, not `.`, and the pick is the scorer's name."""
    texts = {}

    def act(live, step):
        v = live.view
        if v is not None:
            texts[step] = (v.info.content, v.outcome.content, v.note.content,
                           [e["label"] for e in v.entries])  # fmt: skip

    v, out = _run_view(tmp_path, registry, monkeypatch, act)
    for step in ("capture", "preprocess", "estimate"):
        info, outcome, note, _ = texts[step]
        assert "waiting for the `score` stage" in info.lower(), info
        assert "no grasp candidate" not in (info + outcome).lower()
        assert "waiting for the `score` stage" in outcome
        assert f"`{out}`" in note and "`.`" not in note
    assert texts["score"][3] == ["highest"]  # as OUT shows it (result.json's scorer type)
    assert [e["label"] for e in v.entries] == ["highest"]


def _with_info(folder, info):
    doc = json.loads((folder / "result.json").read_text())
    for c in doc["candidates"]:
        c["info"] = dict(info)
    (folder / "result.json").write_text(json.dumps(doc))
    return folder


def test_scorer_info_lists_every_number_pool_score_first(tmp_path, served):
    """D3: the re-rank's info (as configs/pipeline.yaml's stiffness_fge writes it, keys in its
    order): every numeric key, the pool score (the graspability) first with its kind."""
    info = {"scorer": "stiffness_fge", "score_kind": "graspability", "level": 0,
            "angle_index": 7, "tip_depth_m": 0.4934, "contact_depth_m": 0.4734,
            "px_per_m": 516.7, "contact_area": 639, "contact_area_m2": 0.002393,
            "collision_in_grasp_region": 670, "finger_collision": 0,
            "template_px": {"half_opening": 36}, "support_depth_m": 0.5029,
            "height": 0.0095, "mean_stiffness": 0.4612, "pool_score": 0.3677,
            "pool_rank": 0}  # fmt: skip
    v = served(_with_info(write_synthetic_run(tmp_path / "r", width=48, height=36, n=2), info))
    line = next(s for s in v.info.content.split("  \n") if s.startswith("**scorer info**"))
    body = line.removeprefix("**scorer info** ")
    assert body.startswith("pool_score (graspability) 0.3677, pool_rank 0")
    for k in ("finger_collision 0", "support_depth_m 0.5029", "height 0.0095", "level 0"):
        assert k in body, (k, body)
    assert "mean_stiffness" not in body and "..." not in body  # its own line; nothing cut
    many = {f"k{i:02d}": float(i) for i in range(30)}
    v2 = served(_with_info(write_synthetic_run(tmp_path / "m", width=48, height=36, n=2), many))
    assert "k15 15, ... and 14 more" in v2.info.content and "k16" not in v2.info.content
    single = {"score_kind": "graspability", "contact_area": 5}
    v3 = served(_with_info(write_synthetic_run(tmp_path / "s", width=48, height=36, n=2), single))
    assert "**scorer info** score kind graspability, contact_area 5" in v3.info.content


def _detect(tmp_path, with_map):
    tmp_path.mkdir()
    src, out = write_detect_input(tmp_path)
    doc = detect_doc(src, "fge")
    if with_map:
        S = np.full((DETECT_H, DETECT_W), 0.3, np.float32)
        np.save(out / "stiffness.npy", S)
        doc.update(stiffness_npy=str(out / "stiffness.npy"), stiffness_source="pix2stiffness")
    (out / "candidates.json").write_text(json.dumps(doc))
    return out


def test_maps_checkbox_disabled_without_a_map_and_the_background_clause(tmp_path, served):
    """D5: detect without an estimator: *2D maps* disabled (and the legend says why); D4:
    detect with one (no segmentation, no truth): the legend does not call the background
    grey; a run with a segmentation still does."""
    v = served(_detect(tmp_path / "a", with_map=False))
    assert v.maps_cb.disabled and "no 2D maps" in v.stiff_legend.content
    v = served(_detect(tmp_path / "b", with_map=True))
    assert not v.maps_cb.disabled
    assert "grey" not in v.stiff_legend.content
    assert "background is coloured by its estimated stiffness" in v.stiff_legend.content
    assert np.isfinite(v.scene.arrays["stiffness"]).all()  # nothing there is masked grey
    v = served(write_synthetic_run(tmp_path / "r", width=48, height=36, n=2))
    assert not v.maps_cb.disabled and "grey = background (no item)" in v.stiff_legend.content


def test_one_candidate_is_drawn_in_plasmas_top_colour(tmp_path, served):
    """D6: one candidate: plasma's top colour (not its bottom), no "X (left) to X (right)"."""
    v = served(write_synthetic_run(tmp_path / "r", width=48, height=36, n=1))
    top = tuple(round(255 * x) for x in colors.PLASMA[-1])  # the colour map's own anchor
    assert np.abs(np.subtract(v.entries[0]["colour"], top)).max() <= 1
    assert not v.score_bar.visible
    assert "one candidate, score" in v.score_legend.content
    assert "(left) to" not in v.score_legend.content
    v = served(write_synthetic_run(tmp_path / "r5", width=48, height=36, n=5))
    assert v.score_bar.visible and "(left) to" in v.score_legend.content


def test_side_by_side_picks_are_all_opaque(tmp_path, served):
    """D9: "all scorers (side by side)": every scorer's pick opaque (before: the unselected
    at 0.22); one scorer's candidates: the unselected still faded."""
    root = tmp_path / "col"
    for name in ("a", "b", "c"):
        write_synthetic_run(root / "scene" / name, width=48, height=36, n=3)
    v = served(root)
    assert v.scorer_mode.startswith("all scorers") and len(v.entries) == 3
    assert v.box_opacities().min() == 1.0 and v.batches[0].visible
    v.rank.value = 2
    assert v.box_opacities().min() == 1.0
    v.scorer_dd.value = "a"
    assert len(v.entries) == 3 and v.box_opacities().min() < 0.5


def test_sensor_view_uses_the_sensors_field_of_view(tmp_path, served):
    """D7: the *sensor* camera's vertical FOV is the sensor's, 2 atan(H / 2 fy), where the
    image is narrower than the canvas; widened to fit where it is wider; other views 50 deg."""
    v = served(write_synthetic_run(tmp_path / "r", width=64, height=48, n=2))
    fy = 0.9 * 64  # write_synthetic_run: f = 0.9 W
    cam = SimpleNamespace(fov=None, position=None, look_at=None, up_direction=None)
    client = SimpleNamespace(client_id=-7, camera=cam, atomic=contextlib.nullcontext)
    v.set_view("sensor", [client])  # the default canvas, 1200 x 800 (aspect 1.5 > 4 / 3)
    assert cam.fov == pytest.approx(2 * math.atan(48 / (2 * fy)))
    # a 1 : 1 canvas: the 4 : 3 image's width sets it: tan(v / 2) = (W / 2 fx) / 1
    assert v.sensor_fov((800, 800)) == pytest.approx(2 * math.atan(64 / (2 * fy)))
    v.set_view("top", [client])
    assert cam.fov == pytest.approx(math.radians(50))
