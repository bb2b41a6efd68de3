"""`evaluate grasps` records, per stage, the plugin, its distribution and version and the
options with every default filled in (manifest.json, summary.json); a resume whose stages
resolve otherwise (another plugin version, a changed default) is refused with one line naming
the stage, while a manifest from before these were recorded resumes on its arguments alone
(review defect 9). Runs on the test suite's fake world: about a second per evaluation."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest
from conftest import FakePlugin
from pydantic import Field

from gentlegrasp import StiffnessMap, hookimpl
from gentlegrasp.cli import main
from gentlegrasp.config import StrictModel
from gentlegrasp.evaluation import STAGE_CHECKS
from gentlegrasp.plugins import get_registry


class _Level(StrictModel):
    level: float = Field(default=0.25, ge=0.0, le=1.0)
    label: str = "flat"


class _LevelLater(StrictModel):  # the same plugin after an upgrade that changed a default
    level: float = Field(default=0.5, ge=0.0, le=1.0)
    label: str = "flat"


class _Flat:
    def __init__(self, cfg: StrictModel) -> None:
        self.level = cfg.level

    def estimate(self, frame):
        return StiffnessMap(np.full(frame.shape, self.level, np.float32), source="flat")


def _flat_plugin(model: type[StrictModel]) -> object:
    class P:
        @hookimpl
        def register_stiffness_estimators(self, register):
            register("flat_test", _Flat, config=model)

    return P()


@pytest.fixture
def world():
    reg = get_registry()
    reg.register_plugin(FakePlugin(), name="fake-world")
    reg.register_plugin(_flat_plugin(_Level), name="flat-test")
    try:
        yield reg
    finally:
        for name in ("flat-test", "fake-world"):
            if name in reg.records:
                reg.unregister_plugin(name)


def _argv(out: Path, *est: str) -> list[str]:
    return [
        "evaluate", "grasps", "--backend", "fake", "--scenes", "1", "--size", "64",
        "--scorer", "highest", *[a for e in est for a in ("--estimator", e)],
        "--no-progress", "--out", str(out),
    ]  # fmt: skip


def _tree(p: Path) -> dict[str, bytes]:
    return {str(f.relative_to(p)): f.read_bytes() for f in sorted(p.rglob("*")) if f.is_file()}


def _refused(argv: list[str], capsys) -> str:
    capsys.readouterr()
    with pytest.raises(SystemExit) as e:
        main(argv)
    err = capsys.readouterr().err.strip()
    assert e.value.code == 2, err
    assert err.startswith("error: ") and "\n" not in err and "Traceback" not in err, err
    return err


def test_the_manifest_records_plugins_versions_and_resolved_options(world, tmp_path, capsys):
    out = tmp_path / "e"
    (tmp_path / "half.yaml").write_text("{type: constant}\n")
    main(_argv(out, "flat_test", str(tmp_path / "half.yaml")))
    man = json.loads((out / "manifest.json").read_text())
    st = man["stages"]
    assert st["backend"] == {
        "label": "fake", "type": "fake", "plugin": "fake-world", "distribution": None,
        "version": None, "options": {}, "oracle": False, "truth": [],
    }  # fmt: skip
    flat, half = st["estimators"]
    assert flat["plugin"] == "flat-test" and flat["options"] == {"level": 0.25, "label": "flat"}
    assert man["args"]["estimators"][0]["options"] == {}  # what was given: nothing
    # a bundled stage: the core's distribution and its installed version, the default filled
    from importlib.metadata import version

    assert half["label"] == "half" and half["type"] == "constant"
    assert (half["distribution"], half["version"]) == ("gentlegrasp", version("gentlegrasp"))
    assert half["options"] == {"value": 0.5}
    assert json.loads((out / "summary.json").read_text())["stages"] == st
    capsys.readouterr()
    main(_argv(out, "flat_test", str(tmp_path / "half.yaml")))  # nothing changed: resumes
    assert "resuming, 1/1 scenes already done" in capsys.readouterr().out


def test_a_resume_with_another_plugin_version_is_refused(world, tmp_path, capsys, monkeypatch):
    out = tmp_path / "e"
    main(_argv(out, "constant"))
    before = _tree(out)
    rec = world.records["gentlegrasp.estimators"]
    was = rec.version
    monkeypatch.setattr(rec, "version", "99.0")  # as after `pip install -U`
    err = _refused(_argv(out, "constant"), capsys)
    assert (
        f"--out {out}: --estimator constant ('constant'): the folder's scenes were made with "
        f"plugin gentlegrasp.estimators (gentlegrasp {was}), now plugin "
        "gentlegrasp.estimators (gentlegrasp 99.0); resuming would mix the two"
    ) in err
    assert "Start anew with another --out" in err
    assert _tree(out) == before  # nothing written


def test_a_resume_whose_defaults_changed_is_refused(world, tmp_path, capsys):
    out = tmp_path / "e"
    main(_argv(out, "flat_test"))
    before = _tree(out)
    world.unregister_plugin("flat-test")
    world.register_plugin(_flat_plugin(_LevelLater), name="flat-test")  # the upgraded plugin
    err = _refused(_argv(out, "flat_test"), capsys)
    assert (
        "--estimator flat_test ('flat_test'): its options resolve otherwise now "
        "(level: folder has 0.25, now 0.5; a changed default?)"
    ) in err
    assert _tree(out) == before
    # the user's given options are what they were: the arguments alone would have matched
    assert json.loads(before["manifest.json"])["args"]["estimators"][0]["options"] == {}


def test_a_manifest_from_before_stages_were_recorded_still_resumes(world, tmp_path, capsys):
    """Such a manifest records the arguments (labels, types, given options) only; they are
    checked as before, and the stages are recorded from this resume on."""
    out = tmp_path / "e"
    main(_argv(out, "constant"))
    path = out / "manifest.json"
    man = json.loads(path.read_text())
    stages = man.pop("stages")
    path.write_text(json.dumps(man, indent=1))
    capsys.readouterr()
    main(_argv(out, "constant"))
    assert "resuming, 1/1 scenes already done" in capsys.readouterr().out
    now = json.loads(path.read_text())
    assert now["stages"] == stages and now["stages_recorded_after_scenes"] == 1
    assert now["args"] == man["args"]
    # other arguments are still refused for such a folder
    path.write_text(json.dumps(man, indent=1))
    err = _refused([*_argv(out, "constant"), "--seed", "1"], capsys)
    assert "holds an evaluation made with other arguments (--seed: folder has 0" in err


def _without_checks(out: Path) -> dict:
    """Make ``out``'s manifest one from before the stage checks (no ``checks``); returns it."""
    path = out / "manifest.json"
    man = json.loads(path.read_text())
    assert man["checks"] == STAGE_CHECKS >= 2
    del man["checks"]
    path.write_text(json.dumps(man, indent=1))
    return man


def test_a_folder_from_before_the_stage_checks_with_a_third_party_stage_is_refused(
    world, tmp_path, capsys
):
    """Its records may hold what today's checks refuse (review 9 defect 5: a liar scorer's
    folder was re-summarised with rc 0); the fake world's stages are in-process plugins, not
    bundled with gentlegrasp."""
    out = tmp_path / "e"
    main(_argv(out, "constant"))
    _without_checks(out)
    before = _tree(out)
    err = _refused(_argv(out, "constant"), capsys)
    assert err == (
        f"error: --out {out}: its scenes were made before this gentlegrasp's checks of the "
        "stages' results (its manifest records no checks, now checks 2: pose check, "
        "ground-truth gating) and --backend fake (fake-world) is not bundled with gentlegrasp, "
        "so they may hold results these checks refuse; rerun into a new --out"
    )
    assert _tree(out) == before  # nothing written
    main(_argv(tmp_path / "new", "constant"))  # a new --out runs
    assert json.loads((tmp_path / "new" / "manifest.json").read_text())["checks"] == 2


def test_a_folder_from_before_the_stage_checks_with_bundled_stages_resumes(
    world, tmp_path, capsys, monkeypatch
):
    """Bundled stages pass the checks: such a folder resumes (the reviewer's old_x5) and records
    the checks from this resume on (``checks_after_scenes``: the scenes done before)."""
    monkeypatch.setattr(world.records["fake-world"], "distribution", "gentlegrasp")
    out = tmp_path / "e"
    main(_argv(out, "constant"))
    man = _without_checks(out)
    capsys.readouterr()
    main(_argv(out, "constant"))
    assert "resuming, 1/1 scenes already done" in capsys.readouterr().out
    now = json.loads((out / "manifest.json").read_text())
    assert now == {**man, "checks": STAGE_CHECKS, "checks_after_scenes": 1}
    main(_argv(out, "constant"))  # and on, unchanged
    assert json.loads((out / "manifest.json").read_text()) == now


# ------------------------------------------------------------- world revision (review 41 D1)
#: What review 38 changed, as the refusal names it (written here, not read from the code).
REVIEW_38 = (
    "revision 2, review 38 (a074d35): MuJoCo's finger linkage is in the finger's compliant "
    "contact, closing on nothing is slipped, a start pose inside an item is unreachable"
)


def _at_revision(out: Path, revision: object) -> dict:
    """Make ``out``'s manifest one of world revision ``revision`` (None: no key, as before
    the revision was recorded); returns it."""
    path = out / "manifest.json"
    man = json.loads(path.read_text())
    assert man["world_revision"] == 2  # a new run records today's revision
    if revision is None:
        del man["world_revision"]
    else:
        man["world_revision"] = revision
    path.write_text(json.dumps(man, indent=1))
    return man


#: A manifest without the key, in the refusal's words (review 42 D1: not "before review 38").
UNRECORDED = "gentlegrasp up to 2ca9cd4; revision 1 if the run began before a074d35, 2 after"
UNKNOWN = "unknown, this gentlegrasp knows revisions 1-2 (a newer one made it?)"
TWO_WAYS = "finish it with the gentlegrasp that began it, or use another --out"


def _argv2(out: Path) -> list[str]:
    """:func:`_argv` with two scenes, so that a folder can be half done."""
    argv = _argv(out, "constant")
    argv[argv.index("--scenes") + 1] = "2"
    return argv


@pytest.mark.parametrize(
    ("revision", "was", "why", "ways"),
    [
        (
            None,
            "its manifest does not record the world revision its scenes were made at "
            f"({UNRECORDED})",
            REVIEW_38,
            "finish it with the gentlegrasp that began it, use another --out, or, if the run "
            'began after a074d35, add "world_revision": 2 to its manifest.json',
        ),
        (1, "its scenes were made at world revision 1", REVIEW_38, TWO_WAYS),
        (3, "its scenes were made at world revision 3", UNKNOWN, TWO_WAYS),
        (True, "its scenes were made at world revision true", UNKNOWN, TWO_WAYS),
    ],
    ids=["no-key", "1", "newer", "bool"],
)
def test_a_folder_of_another_world_revision_is_not_resumed(
    world, tmp_path, capsys, revision, was, why, ways
):
    """Review 41 D1: a run begun before review 38's outcome rules and physics (a074d35) was
    finished by the new code with rc 0, its summary mixing attempts of both rule sets (10 of
    48 attempts of a MuJoCo bin differ). Now a resume of such a folder is refused in one line,
    exit 2, nothing written; a new --out runs. A manifest without the key is not called
    revision 1 (review 42 D1: every run begun between a074d35 and 2ca9cd4 is revision 2 without
    it), and a true is not a revision (not described as revision 1's)."""
    out = tmp_path / "e"
    main(_argv2(out))
    _at_revision(out, revision)
    (out / "scenes" / "000001.json").unlink()  # half done: a resume would run scene 1
    before = _tree(out)
    assert _refused(_argv2(out), capsys) == (
        f"error: --out {out}: {was}, this gentlegrasp is at world revision 2 of the outcome "
        f"rules and physics. What changed: {why}. An attempt run again may be labelled or "
        f"measured otherwise, so a resume would mix the two in one summary; {ways}"
    )
    assert _tree(out) == before  # nothing written
    (out / "scenes" / "000000.json").unlink()  # one scene file is enough to refuse
    (out / "scenes" / "000007.json").write_text("{}")  # (not even one of the asked-for scenes)
    assert _refused(_argv2(out), capsys).startswith(f"error: --out {out}: {was}, ")


@pytest.mark.parametrize(
    ("revision", "was"), [(None, f"not recorded ({UNRECORDED})"), (1, "1"), (True, "true")]
)
def test_a_finished_folder_of_another_world_revision_is_summarised_with_a_warning(
    world, tmp_path, capsys, revision, was
):
    """Review 42 D1: a finished folder (every asked-for scene's file there) runs no attempt,
    so nothing can mix: it is re-summarised as it was made, with one warning line naming both
    revisions, and its manifest keeps the revision its scenes were made at."""
    out = tmp_path / "e"
    main(_argv2(out))
    summary = (out / "summary.json").read_bytes()
    man = _at_revision(out, revision)
    (out / "summary.json").unlink()
    capsys.readouterr()
    main(_argv2(out))
    cap = capsys.readouterr()
    assert "resuming, 2/2 scenes already done" in cap.out
    assert cap.err.splitlines() == [
        f"warning: --out {out}: its scenes' world revision is {was}, this gentlegrasp's is 2; "
        "all 2 scene(s) are done, so nothing is run: re-summarising them as they were made"
    ]
    assert (out / "summary.json").read_bytes() == summary
    assert json.loads((out / "manifest.json").read_text()) == man  # not stamped revision 2


@pytest.mark.parametrize("revision", [None, 1])
def test_a_folder_of_another_world_revision_without_scenes_resumes_at_this_one(
    world, tmp_path, capsys, revision
):
    """No scene file: nothing made under the old rules is re-used, so it runs, and its
    manifest records today's revision from then on. A stray file in scenes/ that is not a
    scene's .json is not a scene (review 42 D1: a mutant that counted it survived)."""
    out = tmp_path / "e"
    main(_argv(out, "constant"))
    man = _at_revision(out, revision)
    for f in (out / "scenes").iterdir():
        f.unlink()
    (out / "scenes" / "notes.txt").write_text("not a scene")
    capsys.readouterr()
    main(_argv(out, "constant"))
    assert "1/1 scenes already done" not in capsys.readouterr().out
    assert (out / "scenes" / "000000.json").is_file()
    assert json.loads((out / "manifest.json").read_text()) == {**man, "world_revision": 2}


def test_a_folder_of_this_world_revision_resumes(world, tmp_path, capsys):
    out = tmp_path / "e"
    main(_argv(out, "constant"))
    man = json.loads((out / "manifest.json").read_text())
    assert man["world_revision"] == 2 and man["checks"] == STAGE_CHECKS
    capsys.readouterr()
    main(_argv(out, "constant"))
    assert "resuming, 1/1 scenes already done" in capsys.readouterr().out
    assert json.loads((out / "manifest.json").read_text()) == man


def _without_truth(out: Path) -> tuple[dict, dict]:
    """Drop ``oracle`` and ``truth`` from every stage record of ``out``'s manifest, as in a
    folder from before they were recorded; returns (the manifest as written, its stages as
    today's run recorded them)."""
    path = out / "manifest.json"
    man = json.loads(path.read_text())
    stages = man["stages"]
    old = {
        key: (
            {k: v for k, v in recs.items() if k not in ("oracle", "truth")}
            if isinstance(recs, dict)
            else [{k: v for k, v in r.items() if k not in ("oracle", "truth")} for r in recs]
        )
        for key, recs in stages.items()
    }
    man = {**man, "stages": old}
    path.write_text(json.dumps(man, indent=1))
    return man, stages


@pytest.mark.parametrize("checks", [False, True], ids=["pre-checks", "checks-2-no-truth"])
def test_a_resume_fills_the_stage_records_without_truth(
    world, tmp_path, capsys, monkeypatch, checks
):
    """Review 10: a resumed pre-check folder (the reviewer's copy of old_x5) got ``checks: 2``
    but kept stage records without ``truth`` (and ``oracle``); a folder made between the stage
    checks and the ``truth`` record has ``checks: 2`` and no ``truth`` too. The resume fills
    them from today's rule, which the scenes from here on are made under, and records from
    which scene (``truth_recorded_after_scenes``: for the scenes before, what their stages
    were handed is unknown)."""
    monkeypatch.setattr(world.records["fake-world"], "distribution", "gentlegrasp")
    out = tmp_path / "e"
    main(_argv(out, "constant"))
    if not checks:
        _without_checks(out)
    man, stages = _without_truth(out)
    assert "truth" not in man["stages"]["scorers"][0]
    capsys.readouterr()
    main(_argv(out, "constant"))
    assert "resuming, 1/1 scenes already done" in capsys.readouterr().out
    now = json.loads((out / "manifest.json").read_text())
    want = {**man, "stages": stages, "truth_recorded_after_scenes": 1}
    if not checks:
        want.update(checks=STAGE_CHECKS, checks_after_scenes=1)
    assert now == want
    est = now["stages"]["estimators"][0]
    assert (est["label"], est["oracle"], est["truth"]) == ("constant", False, [])
    main(_argv(out, "constant"))  # and on, unchanged
    assert json.loads((out / "manifest.json").read_text()) == now


# ------------------------------------------------------------------ file inputs (review 17 D1)
class _WeightsOpts(StrictModel):
    weights: str | None = None  # a path option by its name: the manifest identifies the file


class _FromFile:
    """An estimator whose stiffness level is read from its ``weights`` file (a checkpoint; a
    run folder: its ``w.txt``)."""

    def __init__(self, cfg: _WeightsOpts) -> None:
        p = Path(cfg.weights or "")
        p = p / "w.txt" if cfg.weights and p.is_dir() else p
        self.level = float(p.read_text()) if cfg.weights else 0.5

    def estimate(self, frame):
        return StiffnessMap(np.full(frame.shape, self.level, np.float32), source="file")


class _FilePlugin:
    @hookimpl
    def register_stiffness_estimators(self, register):
        register("from_file", _FromFile, config=_WeightsOpts)


@pytest.fixture
def file_world(world, tmp_path, monkeypatch):
    """The fake world plus ``from_file``, run from ``tmp_path / "a"``, whose
    ``runs/w.txt`` is the estimator's input; returns (the option file, the input)."""
    world.register_plugin(_FilePlugin(), name="file-test")
    (tmp_path / "a" / "runs").mkdir(parents=True)
    (tmp_path / "a" / "runs" / "w.txt").write_text("0.25\n")
    (tmp_path / "est.yaml").write_text("{type: from_file, weights: runs/w.txt}\n")
    monkeypatch.chdir(tmp_path / "a")
    yield tmp_path / "est.yaml", tmp_path / "a" / "runs" / "w.txt"
    world.unregister_plugin("file-test")


def _sha256(path: Path) -> str:
    import hashlib

    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_the_manifest_identifies_each_file_input(file_world, tmp_path, world):
    est, w = file_world
    out = tmp_path / "e"
    main(_argv(out, str(est)))
    st = json.loads((out / "manifest.json").read_text())["stages"]
    want = {"path": str(w), "kind": "file", "sha256": _sha256(w), "bytes": 5}
    assert st["estimators"][0]["inputs"] == {"weights": want}
    assert st["scorers"][0]["inputs"] == {}  # `highest` reads no file
    assert "inputs" not in st["backend"]  # a backend's cache folder is no input
    assert json.loads((out / "summary.json").read_text())["stages"] == st
    # a folder is identified by every file under it (names and contents)
    from gentlegrasp.evaluation import input_identity

    (w.parent / "sub").mkdir()
    (w.parent / "sub" / "b.bin").write_bytes(b"\0\1")
    got = input_identity("runs")
    assert (got["path"], got["kind"], got["files"], got["bytes"]) == (str(w.parent), "folder", 2, 7)
    (w.parent / "sub" / "b.bin").write_bytes(b"\0\2")
    assert input_identity("runs")["sha256"] != got["sha256"]
    assert input_identity("runs/none.txt") == {
        "path": str(w.parent / "none.txt"),
        "kind": "missing",
    }


def test_a_resume_with_another_checkpoint_is_refused(file_world, tmp_path, capsys, monkeypatch):
    """The reviewer's case: the option file names ``runs/w.txt`` relative to the current folder;
    resumed from another folder whose ``runs/w.txt`` is another model, the scenes of two models
    were mixed in one summary (rc 0). Refused now, nothing written; so is a retrained file in
    place; the same file resumes."""
    est, w = file_world
    out = tmp_path / "e"
    main(_argv(out, str(est)))
    before = _tree(out)
    (tmp_path / "b" / "runs").mkdir(parents=True)
    (tmp_path / "b" / "runs" / "w.txt").write_text("0.75\n")
    monkeypatch.chdir(tmp_path / "b")
    err = _refused(_argv(out, str(est)), capsys)
    assert (
        f"error: --out {out}: --estimator est ('from_file'): its input weights is not the one "
        f"the folder's scenes were made with (it resolves to another path: the folder has {w} "
        f"(file, sha256 {_sha256(w)[:12]}), now {tmp_path / 'b' / 'runs' / 'w.txt'} (file, "
        "sha256 "
    ) in err
    assert "resuming would mix the two in one summary" in err
    assert _tree(out) == before
    monkeypatch.chdir(tmp_path / "a")
    w.write_text("0.30\n")  # retrained in place
    err = _refused(_argv(out, str(est)), capsys)
    assert (
        "its input weights is not the one the folder's scenes were made with (its content " in err
    )
    assert _tree(out) == before
    w.write_text("0.25\n")  # the same bytes again: it resumes
    capsys.readouterr()
    main(_argv(out, str(est)))
    assert "resuming, 1/1 scenes already done" in capsys.readouterr().out


def test_a_manifest_without_inputs_resumes_and_records_them(file_world, tmp_path, capsys):
    """A manifest from before the inputs were recorded cannot tell which file made its scenes:
    it resumes (as a manifest without ``stages`` does) with a warning naming the inputs taken
    from here on, and records them (``inputs_recorded_after_scenes``), so the next resume is
    checked."""
    est, w = file_world
    out = tmp_path / "e"
    main(_argv(out, str(est)))
    path = out / "manifest.json"
    man = json.loads(path.read_text())
    stages = json.loads(json.dumps(man["stages"]))
    for rec in [*man["stages"]["scorers"], *man["stages"]["estimators"]]:
        del rec["inputs"]
    path.write_text(json.dumps(man, indent=1))
    capsys.readouterr()
    main(_argv(out, str(est)))
    got = capsys.readouterr().out
    assert "resuming, 1/1 scenes already done" in got
    assert (
        f"warning: --out {out}: its manifest records no identity of the stages' input files "
        "(made before gentlegrasp recorded them), so the 1 scene(s) done before are not checked "
        f"against them; recorded from here on: --estimator est: weights = {w} (file, sha256 "
    ) in got
    now = json.loads(path.read_text())
    assert now == {**man, "stages": stages, "inputs_recorded_after_scenes": 1}
    w.write_text("0.30\n")  # from here on a changed file is refused
    assert "(its content changed" in _refused(_argv(out, str(est)), capsys)


# -------------------------------------- a default file read when the option is unset (review 19 D5)
@pytest.fixture
def default_world(world, tmp_path, monkeypatch):
    """The fake world plus ``from_default``, an estimator that reads the file its ``weights``
    field declares as ``default_file`` when no ``weights`` is given (pix2stiffness's shipped
    checkpoint, a tracked file a pull can replace); returns that file."""
    shipped = tmp_path / "pkg" / "default.txt"
    shipped.parent.mkdir()
    shipped.write_text("0.25\n")

    class Opts(StrictModel):
        weights: str | None = Field(
            default=None, json_schema_extra={"path": True, "default_file": str(shipped)}
        )

    class FromDefault:
        def __init__(self, cfg: Opts) -> None:
            self.level = float(Path(cfg.weights or shipped).read_text())

        def estimate(self, frame):
            return StiffnessMap(np.full(frame.shape, self.level, np.float32), source="file")

    class Plugin:
        @hookimpl
        def register_stiffness_estimators(self, register):
            register("from_default", FromDefault, config=Opts)

    world.register_plugin(Plugin(), name="default-test")
    monkeypatch.chdir(tmp_path)
    yield shipped
    world.unregister_plugin("default-test")


def test_an_unset_checkpoint_is_identified_by_its_default_file(default_world, tmp_path, capsys):
    """Without ``weights`` the estimator reads its declared default: the manifest identifies
    that file (``default: true``), and a resume after it was replaced (a pull of new shipped
    weights) is refused, nothing written; the same file at another path (a new clone) resumes;
    given ``weights`` the default is not read and not recorded."""
    shipped = default_world
    out = tmp_path / "e"
    main(_argv(out, "from_default"))
    est = json.loads((out / "manifest.json").read_text())["stages"]["estimators"][0]
    want = {"path": str(shipped), "kind": "file", "sha256": _sha256(shipped), "bytes": 5}
    assert est["inputs"] == {"weights": {**want, "default": True}}
    before = _tree(out)
    shipped.write_text("0.75\n")
    err = _refused(_argv(out, "from_default"), capsys)
    assert (
        "--estimator from_default ('from_default'): its input weights is not the one the "
        f"folder's scenes were made with (its content changed: the folder has {shipped} (file, "
        f"sha256 {want['sha256'][:12]}), now {shipped} (file, sha256 "
    ) in err
    assert _tree(out) == before
    shipped.write_text("0.25\n")
    capsys.readouterr()
    main(_argv(out, "from_default"))
    assert "resuming, 1/1 scenes already done" in capsys.readouterr().out
    # the same default file installed elsewhere (a new clone or venv) is the same input
    man = json.loads((out / "manifest.json").read_text())
    man["stages"]["estimators"][0]["inputs"]["weights"]["path"] = "/elsewhere/default.txt"
    (out / "manifest.json").write_text(json.dumps(man, indent=1))
    main(_argv(out, "from_default"))
    assert "resuming, 1/1 scenes already done" in capsys.readouterr().out
    (tmp_path / "w.txt").write_text("0.5\n")
    (tmp_path / "given.yaml").write_text("{type: from_default, weights: w.txt}\n")
    main(_argv(tmp_path / "e2", str(tmp_path / "given.yaml")))
    est = json.loads((tmp_path / "e2" / "manifest.json").read_text())["stages"]["estimators"][0]
    assert list(est["inputs"]) == ["weights"] and "default" not in est["inputs"]["weights"]
    assert est["inputs"]["weights"]["path"] == str(tmp_path / "w.txt")


def test_a_manifest_without_the_default_file_resumes_and_records_it(
    default_world, tmp_path, capsys
):
    """A manifest written before default files were identified (``inputs: {}`` for an unset
    checkpoint) resumes with a warning naming the file taken from here on, records it
    (``default_inputs_recorded_after_scenes``), and the next resume is checked against it."""
    shipped = default_world
    out = tmp_path / "e"
    main(_argv(out, "from_default"))
    path = out / "manifest.json"
    man = json.loads(path.read_text())
    stages = json.loads(json.dumps(man["stages"]))
    man["stages"]["estimators"][0]["inputs"] = {}
    path.write_text(json.dumps(man, indent=1))
    capsys.readouterr()
    main(_argv(out, "from_default"))
    got = capsys.readouterr().out
    assert "resuming, 1/1 scenes already done" in got
    assert (
        f"warning: --out {out}: its manifest records no identity of the stages' default input "
        "files (made before gentlegrasp recorded them), so the 1 scene(s) done before are not "
        "checked against them; recorded from here on: --estimator from_default: weights = "
        f"{shipped} (file, sha256 {_sha256(shipped)[:12]})"
    ) in got
    now = json.loads(path.read_text())
    assert now == {**man, "stages": stages, "default_inputs_recorded_after_scenes": 1}
    capsys.readouterr()
    main(_argv(out, "from_default"))  # recorded: no second warning, nothing changes
    assert "warning" not in capsys.readouterr().out
    assert json.loads(path.read_text()) == now
    shipped.write_text("0.75\n")
    assert "(its content changed" in _refused(_argv(out, "from_default"), capsys)


# ------------------------------------------------ file inputs, review 19 D1-D4 (literal paths,
# the output folder inside the run folder, a folder over the hash limits, one hash per command)
def test_an_evaluation_inside_its_checkpoint_folder_resumes(file_world, tmp_path, capsys):
    """Review 19 D1: ``--out RUN/eval`` with the checkpoint folder RUN was refused on every
    resume ("its content changed": the evaluation's own files were hashed as the model's);
    the manifest counted the lock file, the summary the scene files. Nothing under --out is
    part of the identity now; a change to the model itself is still refused."""
    _, w = file_world
    (tmp_path / "dir.yaml").write_text("{type: from_file, weights: runs}\n")
    out = w.parent / "eval"
    main(_argv(out, str(tmp_path / "dir.yaml")))
    man = json.loads((out / "manifest.json").read_text())
    rec = man["stages"]["estimators"][0]["inputs"]["weights"]
    assert (rec["kind"], rec["files"], rec["bytes"]) == ("folder", 1, 5)
    assert json.loads((out / "summary.json").read_text())["stages"] == man["stages"]
    capsys.readouterr()
    main(_argv(out, str(tmp_path / "dir.yaml")))  # resumes: all scenes done, re-summarised
    assert json.loads((out / "manifest.json").read_text()) == man
    w.write_text("0.75\n")  # retrained in place
    err = _refused(_argv(out, str(tmp_path / "dir.yaml")), capsys)
    assert "its input weights is not the one" in err and "its content changed" in err, err


def test_a_path_with_glob_characters_is_literal(file_world, tmp_path, capsys):
    """Review 19 D2: a checkpoint ``exp[1]/w.txt`` was hashed as a glob pattern (0 files, the
    sha256 of nothing, or another path it matched), so a changed model resumed silently."""
    from gentlegrasp.evaluation import input_identity

    _, w = file_world
    (w.parent / "exp[1]").mkdir()
    (w.parent / "exp1").mkdir()  # what the pattern `exp[1]` matches
    (w.parent / "exp1" / "w.txt").write_text("0.75\n")
    lit = w.parent / "exp[1]" / "w.txt"
    lit.write_text("0.25\n")
    got = input_identity("runs/exp[1]/w.txt")
    assert got == {"path": str(lit), "kind": "file", "sha256": _sha256(lit), "bytes": 5}
    assert input_identity("runs/exp[1]")["files"] == 1
    (tmp_path / "br.yaml").write_text('{type: from_file, weights: "runs/exp[1]/w.txt"}\n')
    out = tmp_path / "e"
    main(_argv(out, str(tmp_path / "br.yaml")))
    rec = json.loads((out / "manifest.json").read_text())["stages"]["estimators"][0]
    assert rec["inputs"]["weights"] == got
    lit.write_text("0.50\n")
    err = _refused(_argv(out, str(tmp_path / "br.yaml")), capsys)
    assert "its content changed" in err, err


def test_a_glob_only_for_an_option_declared_one(tmp_path, monkeypatch):
    """A pattern is expanded only where the plugin declares the option one (the ``files``
    sensor's ``depth`` and ``rgb``): there the matches are identified, a literal name that
    exists first."""
    from gentlegrasp.default_plugins.sensors import FilesConfig
    from gentlegrasp.evaluation import input_identity
    from gentlegrasp.pipeline import glob_option

    fields = FilesConfig.model_fields
    assert glob_option("depth", fields) and glob_option("rgb", fields)
    assert not glob_option("intrinsics", fields) and not glob_option("checkpoint", {})
    monkeypatch.chdir(tmp_path)
    for n in ("d_0.png", "d_1.png"):
        (tmp_path / n).write_bytes(n.encode())
    got = input_identity("d_*.png", glob=True)
    assert (got["kind"], got["files"], got["bytes"]) == ("glob", 2, 14)
    assert input_identity("d_*.png")["kind"] == "missing"  # a literal name: nothing there
    (tmp_path / "d_1.png").write_bytes(b"changed")
    assert input_identity("d_*.png", glob=True)["sha256"] != got["sha256"]


def test_over_the_limits_a_folder_is_identified_by_names_sizes_and_mtimes(tmp_path, monkeypatch):
    """Review 19 D3: over the hash limits a folder was identified by names and sizes only, so
    retraining in place (same architecture: identical byte sizes) resumed. The listing holds
    each file's mtime (ns) now; a rewrite that restores size and mtime is not caught (the
    documented limit)."""
    import gentlegrasp.evaluation._stages as st
    from gentlegrasp.evaluation import input_identity

    monkeypatch.setattr(st, "INPUT_HASH_MAX_FILES", 1)
    run = tmp_path / "big"
    run.mkdir()
    (run / "model.json").write_text("{}")
    m = run / "model.safetensors"
    m.write_bytes(b"\0" * 64)
    os.utime(m, ns=(1_000_000_000, 1_000_000_000))
    a = input_identity(str(run))
    assert (a["content"], a["files"], a["bytes"]) == ("listing", 2, 66)
    m.write_bytes(b"\1" * 64)  # retrained in place: same size, a new mtime
    os.utime(m, ns=(2_000_000_000, 2_000_000_000))
    assert input_identity(str(run))["sha256"] != a["sha256"]
    os.utime(m, ns=(1_000_000_000, 1_000_000_000))  # `touch -r` back: not caught
    assert input_identity(str(run)) == a


def test_each_input_is_hashed_once_per_command(file_world, tmp_path, monkeypatch):
    """Review 19 D4: the inputs were hashed three times per command (out-folder check,
    manifest, summary) and once per stage naming them. Two estimators on one folder: its file
    is read for its hash once."""
    import builtins

    import gentlegrasp.evaluation._stages as st

    _, w = file_world
    (tmp_path / "e1.yaml").write_text("{type: from_file, weights: runs}\n")
    (tmp_path / "e2.yaml").write_text("{type: from_file, weights: runs/}\n")
    reads: list[str] = []

    def counting_open(path, *a, **k):
        reads.append(str(path))
        return builtins.open(path, *a, **k)

    monkeypatch.setattr(st, "open", counting_open, raising=False)
    out = tmp_path / "e"
    main(_argv(out, str(tmp_path / "e1.yaml"), str(tmp_path / "e2.yaml")))
    assert [os.path.realpath(r) for r in reads] == [os.path.realpath(w)]
    stages = json.loads((out / "summary.json").read_text())["stages"]["estimators"]
    assert stages[0]["inputs"]["weights"]["sha256"] == stages[1]["inputs"]["weights"]["sha256"]


def test_a_checkpoint_folder_is_identified_by_what_the_estimator_reads(tmp_path, monkeypatch):
    """Review 20 D1: a training run folder counted every file under it, so a second
    evaluation's output, a lock or a note in it refused every resume. pix2stiffness declares
    what it reads from such a folder (``folder_reads``: ``model.safetensors``); only that
    identifies it, and a changed model still does."""
    from gentlegrasp.evaluation import stage_inputs
    from gentlegrasp_pix2pix._estimator import Pix2StiffnessConfig

    monkeypatch.chdir(tmp_path)
    run = tmp_path / "run"
    run.mkdir()
    (run / "model.safetensors").write_bytes(b"weights")
    opts = {"checkpoint": "run"}
    got = stage_inputs(opts, Pix2StiffnessConfig)["checkpoint"]
    assert (got["kind"], got["files"]) == ("folder", 1)
    (run / "eval2").mkdir()
    (run / "eval2" / "summary.json").write_text("{}")
    (run / "notes.txt").write_text("retrained? no")
    (run / ".eval.lock").write_text("")
    assert stage_inputs(opts, Pix2StiffnessConfig)["checkpoint"] == got
    (run / "model.safetensors").write_bytes(b"other weights")
    assert stage_inputs(opts, Pix2StiffnessConfig)["checkpoint"]["sha256"] != got["sha256"]
    # without the declaration every file counts (a third-party plugin's folder option)
    assert stage_inputs(opts, None)["checkpoint"]["files"] == 4
