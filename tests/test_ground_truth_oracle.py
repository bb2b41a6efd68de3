"""The simulator's ground truth goes only to stages that declare they need it (review 7,
defect 4). A third party's estimator that returns ``frame.stiffness_gt`` (the reviewer's
``e_gt``) scored as a perfect method in `evaluate grasps` and `evaluate stiffness`, and
nothing marked its row. Now a stage is handed ``Frame.stiffness_gt`` (and, an estimator,
``Frame.segmentation``) only when its factory says ``needs_ground_truth = True``; its rows,
manifest and records say ``oracle``. A scorer keeps the segmentation where the scoring
protocol uses it (segmentation contacts, or an option set to ``'segmentation'``). Runs on the
test suite's fake world (a second or two per command)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from _cli_helpers import FAKE_RUN_YAML, run_main
from conftest import FakePlugin, HighestPointScorer

from gentlegrasp import StiffnessMap, hookimpl
from gentlegrasp.config import StrictModel
from gentlegrasp.pipeline import StageCalls
from gentlegrasp.plugins import get_registry

#: (stage, segmentation given, stiffness_gt given) for every frame a test stage was handed.
SEEN: list[tuple[str, bool, bool]] = []


def _saw(who: str, frame) -> None:
    SEEN.append((who, frame.segmentation is not None, frame.stiffness_gt is not None))


class PeekGT:
    """The reviewer's e_gt: returns the frame's ground truth without declaring it."""

    name = "peek_gt"

    def estimate(self, frame):
        _saw(self.name, frame)
        return StiffnessMap(frame.stiffness_gt.astype(np.float32), source="peek")


class DeclaredGT(PeekGT):
    """The same, declared: an oracle."""

    name = "declared_gt"
    needs_ground_truth = True


class BadFlag(PeekGT):
    needs_ground_truth = "yes"


class Flat:
    def estimate(self, frame):
        _saw("flat", frame)
        return StiffnessMap(np.full(frame.shape, 0.5, np.float32), source="flat")


class PeekScorer(HighestPointScorer):
    def score(self, frame, stiffness, gripper):
        _saw("peek_scorer", frame)
        return super().score(frame, stiffness, gripper)


class _Targets(StrictModel):
    targets: str = "all"


class TargetsScorer(PeekScorer):
    """A scorer with an option of its own that asks for the segmentation."""

    run_options = ()

    def __init__(self, o: _Targets) -> None:
        self.o = o


#: (stage, depth_ideal given, the meta keys) for the frames the review-9 stages were handed.
META: list[tuple[str, bool, tuple[str, ...]]] = []


class MetaRecorder(Flat):
    """Records whether it got the noise-free depth and which meta keys (review 9 defect 2)."""

    name = "meta_recorder"

    def estimate(self, frame):
        META.append((self.name, frame.depth_ideal is not None, tuple(sorted(frame.meta))))
        return super().estimate(frame)


class DeclaredMetaRecorder(MetaRecorder):
    name = "declared_meta_recorder"
    needs_ground_truth = True


class MetaScorer(PeekScorer):
    def score(self, frame, stiffness, gripper):
        META.append(("meta_scorer", frame.depth_ideal is not None, tuple(sorted(frame.meta))))
        return super().score(frame, stiffness, gripper)


class DeclaredScorer(PeekScorer):
    """A scorer that is an oracle."""

    needs_ground_truth = True


class SimScorer(PeekScorer):
    """A scorer that reads the simulator (declared, as a sensor or estimator would)."""

    needs_backend = True


class BadRunOptions(HighestPointScorer):
    """Review 29: run_options as one comma-separated string (not a name, not a tuple)."""

    run_options = "mode,contact_source"


class _Style(StrictModel):
    style: str = "segmentation"


class StyleScorer(PeekScorer):
    """Review 9 defect 7: an unrelated option whose value is 'segmentation'."""

    run_options = ()

    def __init__(self, o: _Style) -> None:
        self.o = o


class _Plugin:
    @hookimpl
    def register_stiffness_estimators(self, register):
        register("peek_gt", PeekGT)
        register("declared_gt", DeclaredGT)
        register("bad_flag", BadFlag)
        register("flat", Flat)
        register("meta_recorder", MetaRecorder)
        register("declared_meta_recorder", DeclaredMetaRecorder)

    @hookimpl
    def register_grasp_scorers(self, register):
        register("peek_scorer", PeekScorer)
        register("targets_scorer", TargetsScorer, config=_Targets)
        register("style_scorer", StyleScorer, config=_Style)
        register("meta_scorer", MetaScorer)
        register("declared_scorer", DeclaredScorer)
        register("bad_run_options", BadRunOptions)
        register("sim_scorer", SimScorer)


@pytest.fixture
def world():
    reg = get_registry()
    reg.register_plugin(FakePlugin(), name="fake-world")
    reg.register_plugin(_Plugin(), name="gt-test")
    SEEN.clear()
    META.clear()
    try:
        yield reg
    finally:
        for name in ("gt-test", "fake-world"):
            if name in reg.records:
                reg.unregister_plugin(name)


def _grasps(out: Path, *args: str) -> list[str]:
    return ["evaluate", "grasps", "--backend", "fake", "--scenes", "2", "--size", "64",
            "--no-progress", "--out", str(out), *args]  # fmt: skip


def test_an_estimator_reading_the_ground_truth_undeclared_gets_none_and_is_refused(
    world, tmp_path, capsys
):
    """Before: exit 0, and its row equalled ground_truth's (mean of stiffness 0.8 here)."""
    code, _, err = run_main(
        _grasps(tmp_path / "e", "--scorer", "highest", "--estimator", "peek_gt"), capsys
    )
    assert code == 1, err
    line = err.strip()
    assert "\n" not in line and "Traceback" not in line
    assert line.startswith("error: estimator 'peek_gt' (plugin gt-test) failed in estimator.")
    assert "AttributeError: 'NoneType' object has no attribute 'astype'" in line
    assert "Frame.stiffness_gt, Frame.segmentation and Frame.depth_ideal None: the ground " \
        "truth goes only to a stage whose factory says needs_ground_truth = True" in line  # fmt: skip
    assert SEEN == [("peek_gt", False, False)]
    assert not (tmp_path / "e").exists()  # failed before its first scene: no trace


def test_a_declared_oracle_gets_the_truth_and_its_rows_say_oracle(world, tmp_path, capsys):
    out = tmp_path / "o"
    code, stdout, err = run_main(
        _grasps(out, "--scorer", "highest", "--scorer", "peek_scorer",
                "--estimator", "declared_gt", "--estimator", "flat",
                "--estimator", "truth=ground_truth"),
        capsys,
    )  # fmt: skip
    assert code == 0, err
    assert ("declared_gt", True, True) in SEEN and ("flat", False, False) in SEEN
    summary = json.loads((out / "summary.json").read_text())
    oracle = {(c["scorer"], c["estimator"]): c["oracle"] for c in summary["configs"]}
    assert oracle == {
        ("highest", "declared_gt"): ["estimator"], ("peek_scorer", "declared_gt"): ["estimator"],
        ("highest", "flat"): [], ("peek_scorer", "flat"): [],
        ("highest", "truth"): ["estimator"], ("peek_scorer", "truth"): ["estimator"],
    }  # fmt: skip
    manifest = json.loads((out / "manifest.json").read_text())
    for doc in (summary, manifest):
        flags = {s["label"]: s["oracle"] for s in doc["stages"]["estimators"]}
        assert flags == {"declared_gt": True, "flat": False, "truth": True}
        assert [s["oracle"] for s in doc["stages"]["scorers"]] == [False, False]
        assert doc["stages"]["backend"]["oracle"] is False
    md = (out / "summary.md").read_text()
    assert "| highest | declared_gt (oracle) | 2 |" in md
    assert "| highest | flat | 2 |" in md and "| highest | truth (oracle) | 2 |" in md
    assert "(oracle): the stage was handed the simulator's ground truth." in md
    assert "│ highest     │ declared_gt (oracle) │" in stdout
    assert "│ highest     │ flat                 │" in stdout
    # the declared oracle reads what ground_truth reads: the same numbers
    by = {(c["scorer"], c["estimator"]): c["overall"] for c in summary["configs"]}
    assert by[("highest", "declared_gt")] == by[("highest", "truth")]


@pytest.mark.parametrize(
    ("args", "scorer_sees_segmentation"),
    [
        ([], True),  # single mode: segmentation contacts, the paper's §4.2 protocol
        (["--contact-source", "depth"], False),
    ],
)
def test_scorers_keep_the_segmentation_only_where_the_protocol_uses_it(
    world, tmp_path, capsys, args, scorer_sees_segmentation
):
    code, _, err = run_main(
        _grasps(tmp_path / "s", "--scorer", "peek_scorer", "--estimator", "flat", *args), capsys
    )
    assert code == 0, err
    assert set(SEEN) == {("flat", False, False), ("peek_scorer", scorer_sees_segmentation, False)}


def test_a_scorer_option_set_to_segmentation_keeps_it(world, tmp_path, capsys):
    (tmp_path / "tg.yaml").write_text("{type: targets_scorer, targets: segmentation}\n")
    argv = _grasps(tmp_path / "t", "--contact-source", "depth", "--scorer",
                   str(tmp_path / "tg.yaml"), "--estimator", "flat")  # fmt: skip
    code, _, err = run_main(argv, capsys)
    assert code == 0, err
    assert ("peek_scorer", True, False) in SEEN  # never the stiffness


def test_only_the_declared_options_unlock_the_segmentation_and_the_manifest_says_so(
    world, tmp_path, capsys
):
    """Review 9 defect 7: any option whose value was 'segmentation' (the reviewer's ``mode:
    segmentation``) unlocked the true item mask, and no record said which stage saw it. Now
    only the run's contact source and the declaring options (``contact_source``, ``targets``)
    do, and every stage's provenance lists the ground-truth fields it was handed."""
    (tmp_path / "tg.yaml").write_text("{type: targets_scorer, targets: segmentation}\n")
    (tmp_path / "st.yaml").write_text("{type: style_scorer, style: segmentation}\n")
    out = tmp_path / "m"
    argv = _grasps(out, "--contact-source", "depth", "--scorer", str(tmp_path / "st.yaml"),
                   "--scorer", str(tmp_path / "tg.yaml"), "--estimator", "flat",
                   "--estimator", "truth=ground_truth")  # fmt: skip
    code, _, err = run_main(argv, capsys)
    assert code == 0, err
    assert {s for s in SEEN if s[0] == "peek_scorer"} == {
        ("peek_scorer", False, False),  # style_scorer
        ("peek_scorer", True, False),  # targets_scorer
    }
    assert len([s for s in SEEN if s == ("peek_scorer", False, False)]) == 4  # 2 scenes x 2
    for doc in ("manifest.json", "summary.json"):
        stages = json.loads((out / doc).read_text())["stages"]
        assert {s["label"]: s["truth"] for s in stages["scorers"]} == {
            "st": [],
            "tg": ["segmentation"],
        }
        assert {s["label"]: s["truth"] for s in stages["estimators"]} == {
            "flat": [],
            "truth": ["stiffness_gt", "segmentation", "depth_ideal"],
        }
        assert stages["backend"]["truth"] == []
    # the run's segmentation contacts hand it to every scorer alike, and the records say so
    out = tmp_path / "seg"
    code, _, err = run_main(_grasps(out, "--scorer", str(tmp_path / "st.yaml"), "--estimator",
                                    "flat"), capsys)  # fmt: skip
    assert code == 0, err
    stages = json.loads((out / "manifest.json").read_text())["stages"]
    assert [s["truth"] for s in stages["scorers"]] == [["segmentation"]]


def test_evaluate_grasps_withholds_the_ideal_depth_and_the_scene_seed(world, tmp_path, capsys):
    """Review 9 defect 2: ``depth_ideal`` (noise-free depth, against FGE's noisy SR305 depth)
    reached every estimator and scorer, and ``meta['seed']`` is the scene's seed (it rebuilds
    the scene). Now only an oracle gets them."""
    argv = _grasps(tmp_path / "d", "--scorer", "meta_scorer", "--estimator", "meta_recorder",
                   "--estimator", "declared_meta_recorder")  # fmt: skip
    code, _, err = run_main(argv, capsys)
    assert code == 0, err
    plain = ("capture", "noise", "noise_scale", "range_m", "sensor")  # the fake has no name
    assert set(META) == {
        ("meta_recorder", False, plain),
        ("meta_scorer", False, plain),
        ("declared_meta_recorder", True, tuple(sorted((*plain, "seed")))),
    }


def test_a_needs_ground_truth_that_is_not_a_bool_is_the_plugins_bug(world, tmp_path, capsys):
    code, _, err = run_main(
        _grasps(tmp_path / "b", "--scorer", "highest", "--estimator", "bad_flag"), capsys
    )
    assert code == 1, err
    assert err.strip() == (
        "error: estimator 'bad_flag' (plugin gt-test): its factory's needs_ground_truth = 'yes' "
        "is not True or False (docs/plugins.md, 'Ground truth')"
    )
    assert SEEN == [] and not (tmp_path / "b").exists()


DATA = Path(__file__).resolve().parent / "data" / "real"
#: a perception-only config: no simulator, the recorded images of tests/data/real
NO_SIMULATOR = (
    "backend: {type: none}\nexecute: {enabled: false}\n"
    f"sensor: {{type: files, depth: '{DATA}/depth_000.png', intrinsics: '{DATA}/intrinsics.json'}}\n"
)


@pytest.mark.parametrize(
    "stages, section, name",
    [
        ("estimator: {type: declared_gt}\nscorer: {type: highest}\n", "estimator", "declared_gt"),
        ("scorer: {type: declared_scorer}\n", "scorer", "declared_scorer"),
    ],
)
@pytest.mark.parametrize("command", ["validate", "run"])
def test_an_oracle_without_a_simulator_is_refused_before_anything_runs(
    world, tmp_path, capsys, command, stages, section, name
):
    """Review 29: the docs' oracle (``needs_ground_truth = True``, no ``needs_backend``) in a
    perception-only config passed `validate`, then `run` failed in ``estimate()`` with an
    AttributeError on the None ground truth: refused like a stage that needs a backend."""
    cfg = tmp_path / "c.yaml"
    cfg.write_text(NO_SIMULATOR + stages)
    out = tmp_path / "r"
    args = [command, cfg] + (["--out", out] if command == "run" else [])
    code, stdout, err = run_main(args, capsys)
    assert code == 2, stdout + err
    assert err.strip() == (
        f"error: {cfg}: {section}.type: {name!r} is an oracle (its factory says "
        "needs_ground_truth = True) and the ground truth comes from the simulator (no backend: "
        "perception only; give a simulator backend, e.g. `backend: {type: pybullet}`, or use "
        + ("an estimator that works on images, e.g. pix2stiffness)" if section == "estimator"
           else "a scorer, e.g. fge)")
    )  # fmt: skip
    assert "running" not in stdout and SEEN == [] and not out.exists()
    cfg.write_text(NO_SIMULATOR + "estimator: {type: flat}\nscorer: {type: highest}\n")
    assert run_main(["validate", cfg], capsys)[0] == 0  # a method is fine there


@pytest.mark.parametrize("command", ["validate", "run"])
def test_a_scorer_that_needs_a_backend_is_refused_without_one(world, tmp_path, capsys, command):
    """A scorer factory's ``needs_backend = True`` was not read (only sensors' and
    estimators'): a perception-only config passed `validate` and `run` built it with no
    simulator. Refused as an estimator that needs one is."""
    cfg = tmp_path / "c.yaml"
    cfg.write_text(NO_SIMULATOR + "estimator: {type: flat}\nscorer: {type: sim_scorer}\n")
    out = tmp_path / "r"
    args = [command, cfg] + (["--out", out] if command == "run" else [])
    code, stdout, err = run_main(args, capsys)
    assert code == 2, stdout + err
    assert err.strip() == (
        f"error: {cfg}: scorer.type: 'sim_scorer' needs a simulator backend (no backend: "
        "perception only; give a simulator backend, e.g. `backend: {type: pybullet}`, or use a "
        "scorer that works on images, e.g. fge)"
    )
    assert "running" not in stdout and not out.exists()


@pytest.mark.parametrize("command", ["validate", "run"])
def test_validate_refuses_the_bad_declarations_that_the_commands_refuse(
    world, tmp_path, capsys, command
):
    """Review 29: `validate` said ok to ``needs_ground_truth = 'yes'`` (refused by `run` and
    `evaluate` once running) and to a malformed ``run_options`` (refused by `evaluate
    grasps`); both are the plugin's bug, refused before anything runs, exit 1, by the
    commands' own checks."""
    for stages, want in (
        (
            "estimator: {type: bad_flag}\nscorer: {type: highest}\n",
            "estimator 'bad_flag' (plugin gt-test): its factory's needs_ground_truth = 'yes' is "
            "not True or False (docs/plugins.md, 'Ground truth')",
        ),
        (
            "estimator: {type: flat}\nscorer: {type: bad_run_options}\n",
            "scorer 'bad_run_options' (plugin gt-test): its factory's run_options = "
            "'mode,contact_source' is not one of 'mode', 'contact_source' or a tuple of them, "
            "e.g. run_options = ('mode', 'contact_source') (docs/plugins.md)",
        ),
    ):
        cfg = tmp_path / "c.yaml"
        cfg.write_text(
            "backend: {type: fake}\nsensor: {type: fake_cam, width: 64, height: 48}\n"
            f"{stages}scene: {{mode: table, seed: 1}}\n"
        )
        out = tmp_path / "r"
        args = [command, cfg] + (["--out", out] if command == "run" else [])
        code, stdout, err = run_main(args, capsys)
        assert (code, err.strip()) == (1, f"error: {cfg}: {want}"), stdout + err
        assert "running" not in stdout and SEEN == [] and not out.exists()


def _run_config(tmp_path: Path, estimator: str) -> Path:
    cfg = tmp_path / f"{estimator}.yaml"
    text = FAKE_RUN_YAML.replace("{type: constant, value: 0.4}", f"{{type: {estimator}}}")
    assert text != FAKE_RUN_YAML
    cfg.write_text(text)
    return cfg


def test_run_hands_the_truth_only_to_an_oracle_and_says_so(world, tmp_path, capsys):
    code, stdout, err = run_main(
        ["run", str(_run_config(tmp_path, "declared_gt")), "--out", str(tmp_path / "r")], capsys
    )
    assert code == 0, err
    assert "note: estimator 'declared_gt' (plugin gt-test) is handed the ground truth: an " \
        "oracle, not a method" in stdout  # fmt: skip
    res = json.loads((tmp_path / "r" / "result.json").read_text())
    assert res["oracle"] == ["estimator"]
    assert res["truth"] == {"estimator": ["stiffness_gt", "segmentation", "depth_ideal"],
                            "scorer": []}  # fmt: skip
    SEEN.clear()
    code, _, err = run_main(
        ["run", str(_run_config(tmp_path, "flat")), "--out", str(tmp_path / "f")], capsys
    )
    assert code == 0, err
    res = json.loads((tmp_path / "f" / "result.json").read_text())
    assert res["oracle"] == [] and res["truth"] == {"estimator": [], "scorer": []}
    assert SEEN == [("flat", False, False)]
    code, _, err = run_main(
        ["run", str(_run_config(tmp_path, "peek_gt")), "--out", str(tmp_path / "p")], capsys
    )
    assert code == 1 and "needs_ground_truth = True" in err, err


def test_stage_calls_withhold_the_truth_from_an_undeclared_stage(fake_frame):
    """The in-process API (a StageCalls without a policy for the key): the stage object's own
    needs_ground_truth decides; the frame passed in is left as it was."""
    calls = StageCalls()
    S = calls.estimate("e", DeclaredGT(), fake_frame)
    np.testing.assert_array_equal(S.values, fake_frame.stiffness_gt)
    with pytest.raises(Exception, match="needs_ground_truth = True"):
        calls.estimate("e2", PeekGT(), fake_frame)
    assert fake_frame.stiffness_gt is not None and fake_frame.segmentation is not None
    calls.truth["s"] = ("segmentation",)
    calls.score("s", PeekScorer(), fake_frame, None, None, executed=False)
    calls.score("s2", PeekScorer(), fake_frame, None, None, executed=False)
    assert SEEN[-2:] == [("peek_scorer", True, False), ("peek_scorer", False, False)]
