"""Review 37: an integer beyond float range (valid JSON: Python's ``json`` reads a 400-digit
number as an ``int``, on which ``float()`` / ``math.isfinite`` raise OverflowError and
``np.isfinite`` TypeError) in any number of an input or output file is a bad value: one line,
exit 2, naming the file and the key (or, for a number the viewer only shows, "n/a"), never a
traceback. And the sizes an edited file names are checked before an image of them is made."""

from __future__ import annotations

import copy
import json
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from _cli_helpers import error_line, run_with_detect
from _viewer_helpers import detect_doc, write_detect_input

from gentlegrasp._validate import finite_float, is_finite_number, number_text
from gentlegrasp.errors import UserError

BIG = 10**400
K = {"width": 64, "height": 48, "fx": 80.0, "fy": 80.0, "cx": 31.5, "cy": 23.5}


# ----------------------------------------------------------------------------- the helper
@pytest.mark.parametrize(
    "v, want",
    [
        (3, 3.0),
        (-2.5, -2.5),
        (np.float32(0.5), 0.5),
        (np.int64(7), 7.0),
        (2**1023, float(2**1023)),  # the largest power of two a float holds
        (BIG, None),
        (-BIG, None),
        (2**1024, None),  # the first one it does not
        (float("nan"), None),
        (float("-inf"), None),
        (True, None),
        ("3", None),
        (None, None),
        (np.complex64(1), None),
    ],
)
def test_finite_float(v, want):
    assert finite_float(v) == want
    assert is_finite_number(v) is (want is not None)


def test_number_text_cuts_a_long_int():
    assert number_text(300) == "300"
    assert number_text(BIG) == "100000000000... (401 digits)"
    assert number_text(-BIG).endswith("(401 digits)")


# ----------------------------------------------------------------------------- D1: intrinsics
@pytest.mark.parametrize("key", ["fx", "fy", "cx", "cy"])
@pytest.mark.parametrize("sign", [1, -1])
def test_detect_intrinsics_with_a_400_digit_number(tmp_path, monkeypatch, capsys, key, sign):
    """D1: was 'OverflowError ... (a bug in the plugin?)', exit 1."""
    depth = tmp_path / "d.npy"
    np.save(depth, np.full((48, 64), 0.8, np.float32))
    kf = tmp_path / "K.json"
    kf.write_text(json.dumps({**K, key: sign * BIG}))
    out = tmp_path / "out"
    code, o, e = run_with_detect(
        ["detect", "--depth", depth, "--intrinsics", kf, "--out", out], monkeypatch, capsys
    )
    line = error_line(code, o, e)
    assert f"--intrinsics {kf}: {key} " in line and "(401 digits) is not allowed" in line, line
    assert not out.exists()


def test_files_sensor_intrinsics_with_a_400_digit_number(tmp_path):
    """D1: the ``files`` sensor reads its ``intrinsics:`` file with the same check."""
    from gentlegrasp.depthio import read_intrinsics

    kf = tmp_path / "K.json"
    kf.write_text(json.dumps({**K, "fy": BIG}))
    with pytest.raises(UserError, match=r"intrinsics .*K\.json: fy 1000.*is not allowed"):
        read_intrinsics(kf, what="intrinsics")


@pytest.mark.parametrize("name", ["depth_scale", "camera_height"])
def test_read_depth_refuses_a_huge_int_scale(tmp_path, name):
    from gentlegrasp.depthio import read_depth

    f = tmp_path / "d.npy"
    np.save(f, np.full((4, 4), 0.8, np.float32))
    with pytest.raises(UserError, match=r"--(depth-scale|camera-height) 1000.*positive finite"):
        read_depth(f, **{name: BIG})


def test_camera_intrinsics_from_dict_names_the_key():
    from gentlegrasp.types import CameraIntrinsics

    with pytest.raises(ValueError, match=r"CameraIntrinsics\.cy: expected a finite number"):
        CameraIntrinsics.from_dict({**K, "cy": -BIG})


# ----------------------------------------------------------------------------- D2: fuzz
def _run(root: Path) -> tuple[Path, str]:
    from gentlegrasp._viewer.synthetic import write_synthetic_run

    folder = write_synthetic_run(root / "run", width=64, height=48, n=2)
    doc = json.loads((folder / "result.json").read_text())
    doc["candidates"][0]["info"] = {"level": 1, "px_per_m": 300.0, "pool_score": 0.5}
    (folder / "result.json").write_text(json.dumps(doc))
    return folder, "result.json"


def _detect(root: Path) -> tuple[Path, str]:
    root.mkdir(parents=True, exist_ok=True)
    src, out = write_detect_input(root)
    info = {"level": 0, "angle_index": 2, "tip_depth_m": 0.47, "contact_area": 12, "height": 0.03}
    doc = detect_doc(src, "fge", info=info, pose_cam=np.eye(4).tolist(), angle_rad=0.0)
    (out / "candidates.json").write_text(json.dumps(doc))
    return out, "candidates.json"


def _evaluation(root: Path) -> Path:
    """An evaluation of two scenes, the first frame kept (the second drawn on the fallback)."""
    ev = root / "ev"
    sd = ev / "scenes"
    sd.mkdir(parents=True)
    man = {"format": "gentlegrasp.evaluate/1", "args": {"mode": "single", "force": 40.0}}
    (ev / "manifest.json").write_text(json.dumps(man))
    np.savez_compressed(sd / "000000.npz", depth=np.full((40, 48), 0.6, np.float32), fx=50.0)
    for k in range(2):
        att = {"scene": k, "scorer": "fge", "estimator": "constant", "attempt": 0,
               "success": True, "reason": "ok", "item": "box", "l_c_mm": 60.0, "l_g_mm": 55.0,
               "slip_close_mm": 1.0, "slip_lift_mm": 2.0, "deformation_rate_pct": 7.5,
               "predicted_closure_mm": 58.0, "mean_of_stiffness": 0.4,
               "grasp": {"row": 20, "col": 24, "angle_deg": 90.0, "opening_mm": 90.0,
                         "depth_m": 0.52, "score": 0.5}}  # fmt: skip
        (sd / f"{k:06d}.json").write_text(json.dumps({"scene": k, "attempts": [att]}))
    return ev


def _eval_scene(root: Path) -> tuple[Path, str]:
    return _evaluation(root), "scenes/000001.json"  # the second scene: picked in the browser


def _eval_manifest(root: Path) -> tuple[Path, str]:
    return _evaluation(root), "manifest.json"


def _leaves(x: Any, at: tuple = ()) -> list[tuple]:
    """Paths of the numeric leaves of a JSON document (the first item of each list)."""
    if isinstance(x, dict):
        return [p for k, v in x.items() for p in _leaves(v, (*at, k))]
    if isinstance(x, list):
        return [p for i, v in enumerate(x[:1]) for p in _leaves(v, (*at, i))]
    return [at] if isinstance(x, int | float) and not isinstance(x, bool) else []


@pytest.fixture(scope="module")
def server():
    import viser

    s = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    yield s
    s.stop()


@pytest.mark.parametrize("make", [_run, _detect, _eval_scene, _eval_manifest])
def test_every_number_as_a_400_digit_int_is_a_user_error_or_shown(tmp_path, server, make):
    """D2: each numeric leaf in turn set to +-10**400 (the sign alternating): opening the
    folder, loading every scene (what picking it in the browser does) and drawing the first
    scene either raise UserError naming the file or work; before, some 40 of the leaves gave
    OverflowError / TypeError, a traceback of ``view``."""
    from gentlegrasp._viewer.sources import open_folder
    from gentlegrasp.viewer import build_scene

    src, rel = make(tmp_path / "src")
    doc = json.loads((src / rel).read_text())
    leaves = _leaves(doc)
    assert leaves and ("manifest" in rel or len(leaves) >= 10), leaves
    bugs = []
    for i, at in enumerate(leaves):
        d = copy.deepcopy(doc)
        x = d
        for k in at[:-1]:
            x = x[k]
        x[at[-1]] = BIG if i % 2 == 0 else -BIG
        case = tmp_path / "case"
        shutil.rmtree(case, ignore_errors=True)
        shutil.copytree(src, case, symlinks=True)
        (case / rel).write_text(json.dumps(d))
        try:
            col = open_folder(case)
            for name in col.names:
                col.scene(name)
            build_scene(server, col)
        except UserError as e:
            assert "\n" not in str(e) and str(case) in str(e), (at, e)
        except Exception as e:  # noqa: BLE001 - collected: every failing leaf at once
            bugs.append(f"{at}: {type(e).__name__}: {e}"[:160])
    assert not bugs, "\n".join(bugs)


def test_huge_outcome_and_info_values_are_shown_as_n_a(tmp_path, server):
    """D2: a number the panel only shows (an outcome, a scorer's info) is 'n/a (not a finite
    number)', as a missing one is 'n/a'."""
    from gentlegrasp._viewer.scene import _fmt
    from gentlegrasp._viewer.sources import _number

    assert _fmt(BIG, 1000, " mm") == "n/a (not a finite number)"
    assert _fmt(0.0123, 1000, " mm", ".1f") == "12.3 mm"
    assert _number(-BIG) is None and _number(2) == 2.0


@pytest.mark.parametrize("value", [2**63, BIG, -(10**7)])
@pytest.mark.parametrize("key", ["row", "col"])
def test_a_pixel_beyond_any_image_is_a_schema_error(tmp_path, key, value):
    """D2: ``row`` / ``col`` were unbounded ints (2**63: 'Python int too large to convert to C
    long'); now within +-1e6, the largest image side an intrinsics file may name."""
    from gentlegrasp._viewer.sources import open_folder

    src, rel = _run(tmp_path)
    doc = json.loads((src / rel).read_text())
    doc["candidates"][0][key] = value
    (src / rel).write_text(json.dumps(doc))
    with pytest.raises(UserError, match=rf"result\.json: candidates\[0\]\.{key}: Input should be"):
        open_folder(src)


def test_a_bad_second_scene_is_said_in_the_panel(tmp_path, server):
    """D2: picking a scene whose loader fails (here by an error the loaders do not expect)
    shows the 'cannot show' note instead of raising in viser's callback thread."""
    from gentlegrasp._viewer.sources import open_folder
    from gentlegrasp.viewer import build_scene

    col = open_folder(_evaluation(tmp_path))
    view = build_scene(server, col)["view"]
    second = col.names[1]

    def broken() -> None:
        raise OverflowError("int too large to convert to float")

    col.loaders[second] = broken
    view.load_scene(second)
    assert f"**cannot show {second}**: OverflowError: int too large" in view.note.content
    assert view.scene_name == col.names[0]  # the shown scene stays


# ----------------------------------------------------------------------------- D3: sizes
@pytest.mark.parametrize(
    "wh", [(20000, 20000), (4000, 3000), (BIG, 1)], ids=["400MP", "12MP", "huge"]
)
def test_detect_output_naming_a_huge_image_is_refused_before_allocating(tmp_path, wh):
    """D3: with the depth file unusable, the fallback plane was ``np.full((H, W))`` of the
    intrinsics' size (20000 x 20000: 3.6 GB; 10**400: a traceback)."""
    from gentlegrasp._viewer.sources import open_folder

    out, rel = _detect(tmp_path)
    doc = json.loads((out / rel).read_text())
    doc["intrinsics"].update(width=wh[0], height=wh[1])
    (out / rel).write_text(json.dumps(doc))
    with pytest.raises(UserError, match=r"candidates\.json: intrinsics: .* is above the 8 MP"):
        open_folder(out)


def test_detect_output_at_8_mp_is_still_opened(tmp_path):
    """The bound is detect's own: 8 MP (8 * 2**20 pixels) is opened (a plane of it)."""
    from gentlegrasp._viewer.sources import open_folder

    out, rel = _detect(tmp_path)
    doc = json.loads((out / rel).read_text())
    doc["intrinsics"].update(width=4096, height=2048)
    doc["depth_file"] = str(tmp_path / "missing.png")
    (out / rel).write_text(json.dumps(doc))
    sc = open_folder(out).scene("detect")
    assert sc.arrays["depth"].shape == (2048, 4096)


def test_evaluation_frame_naming_a_huge_image_is_refused(tmp_path):
    """D3: an evaluation's kept frame whose npz header names a 20000 x 20000 depth (the size of
    the fallback plane of every scene without a frame) is refused from the header."""
    import zipfile

    from numpy.lib import format as npy

    from gentlegrasp._viewer.sources import open_folder

    ev = _evaluation(tmp_path)
    f = ev / "scenes" / "000000.npz"
    with zipfile.ZipFile(f, "w") as zf:
        with zf.open("depth.npy", "w") as fh:  # a header only: no 1.6 GB of data behind it
            npy.write_array_header_1_0(
                fh, {"descr": "<f4", "fortran_order": False, "shape": (20000, 20000)}
            )
        with zf.open("fx.npy", "w") as fh:
            np.lib.format.write_array(fh, np.array(50.0))
    with pytest.raises(UserError, match=r"000000\.npz: array 'depth'.* above the 8 MP"):
        open_folder(ev)
