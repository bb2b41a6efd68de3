"""Bad configs give one clear message naming file, key path, value and what is allowed, and exit 2."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest
from _cli_helpers import run_main

import gentlegrasp.plugins as plugins_mod
from gentlegrasp import StiffnessMap, hookimpl
from gentlegrasp.cli import main
from gentlegrasp.config import StrictModel, load_config
from gentlegrasp.plugins import PluginRecord

GOOD = """
backend: {type: fake}
sensor: {type: fake_cam, width: 64, height: 48}
estimator: {type: constant, value: 0.4}
scorer: {type: highest}
scene: {mode: table, seed: 1}
execute: {force: 62.5}
"""


@pytest.fixture(autouse=True)
def _use_fake_registry(registry, monkeypatch):
    monkeypatch.setattr(plugins_mod, "_REGISTRY", registry)


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "cfg.yaml"
    p.write_text(text)
    return p


def _exit_and_stderr(capsys, *args: str) -> tuple[int, str, str]:
    with pytest.raises(SystemExit) as e:
        main(list(args))
    out = capsys.readouterr()
    return e.value.code, out.out, out.err


def test_good_config_validates(tmp_path, capsys, registry):
    p = _write(tmp_path, GOOD)
    cfg = load_config(p, registry)
    assert cfg.estimator.options == {"value": 0.4}
    main(["validate", str(p)])
    assert (
        "ok (backend=fake, sensor=fake_cam, estimator=constant, scorer=highest)"
        in capsys.readouterr().out
    )


BAD = [
    # (yaml text, expected substrings of the message)
    (
        GOOD.replace("type: constant", "type: constnt"),
        [
            "estimator.type",
            "unknown stiffness estimator 'constnt'",
            "did you mean 'constant'",
            "ground_truth",
        ],
    ),
    (
        GOOD.replace("value: 0.4", "valeu: 0.4"),
        ["cfg.yaml: estimator.valeu", "unknown option", "did you mean 'value'", "Allowed: value"],
    ),
    (
        GOOD.replace("value: 0.4", "value: lots"),
        ["cfg.yaml: estimator.value", "valid number", "'lots'"],
    ),
    (
        GOOD.replace("value: 0.4", "value: 3"),
        ["cfg.yaml: estimator.value", "less than or equal to 1", "got 3"],
    ),
    (GOOD.replace("width: 64", "width: [1]"), ["cfg.yaml: sensor.width", "valid integer"]),
    (
        GOOD.replace("mode: table", "mode: floor"),
        ["cfg.yaml: scene.mode", "'table' or 'bin'", "'floor'"],
    ),
    (
        GOOD.replace("force: 62.5", "force: 500"),
        ["cfg.yaml: execute.force", "less than or equal to 125"],
    ),
    (GOOD + "scorr: {type: x}\n", ["cfg.yaml: scorr", "unknown option", "did you mean 'scorer'"]),
    (
        GOOD.replace("scorer: {type: highest}", ""),
        ["cfg.yaml: scorer", "required option is missing"],
    ),
    (
        GOOD.replace("backend: {type: fake}", "backend: {type: fake"),
        ["cfg.yaml: YAML syntax error at line"],
    ),
    ("- just\n- a list\n", ["top level must be a mapping"]),
    # the other problems are named by kind: an unknown key is not "more missing options"
    (
        GOOD.replace("scorer: {type: highest}", "foo: 1"),
        ["cfg.yaml: scorer: required option is missing (unknown key: foo)"],
    ),
    (
        "foo: 1\nbar: 2\nscene: {seed: -1, mode: x}\n",
        [
            "cfg.yaml: sensor: required option is missing (also missing: scorer; "
            "unknown keys: foo, bar; and 2 more invalid: scene.mode, scene.seed)"
        ],
    ),
    # a misspelt key is described as the typo (with its did-you-mean), not as a missing key
    (
        GOOD.replace("scorer:", "scorr:"),
        ["cfg.yaml: scorr: unknown option; did you mean 'scorer'?"],
    ),
    (
        GOOD.replace("type: highest", "type: highest, depth: 3"),
        ["scorer", "'highest' takes no options"],
    ),
]


@pytest.mark.parametrize("text, expected", BAD)
def test_bad_config_corpus(tmp_path, capsys, text, expected):
    p = _write(tmp_path, text)
    code, _, err = _exit_and_stderr(capsys, "validate", str(p))
    assert code == 2
    assert "Traceback" not in err
    for s in expected:
        assert s in err, f"{s!r} not in {err!r}"


def test_missing_file_and_directory(tmp_path, capsys):
    code, _, err = _exit_and_stderr(capsys, "validate", str(tmp_path / "absent.yaml"))
    assert code == 2 and "absent.yaml: config file not found" in err
    code, _, err = _exit_and_stderr(capsys, "run", str(tmp_path), "--out", str(tmp_path / "o"))
    assert code == 2 and "is a directory" in err


def test_run_writes_result_and_images(tmp_path, capsys):
    p = _write(tmp_path, GOOD)
    out = tmp_path / "out"
    main(["run", str(p), "--out", str(out)])
    printed = capsys.readouterr().out
    assert "chosen grasp" in printed and "deformation rate 5.00 %" in printed
    res = json.loads((out / "result.json").read_text())
    assert res["format"] == "gentlegrasp.result/1"
    assert set(res["timings_s"]) == {
        "reset",
        "capture",
        "preprocess",
        "estimate",
        "score",
        "execute",
    }
    assert res["outcome"]["deformation_rate_pct"] == pytest.approx(5.0)
    for name in ("rgb", "depth", "stiffness", "stiffness_gt", "grasps", "overview"):
        assert (out / f"{name}.png").stat().st_size > 0


NESTED_TYPOS = [
    ("execute: {force: 62.5}", "execute: {forse: 62.5}", "execute.forse", "force", "enabled, force"),
    ("", "gripper: {max_openin: 0.1}\n", "gripper.max_openin", "max_opening", "min_opening"),
    ("scene: {mode: table, seed: 1}", "scene: {mode: table, sed: 1}", "scene.sed", "seed", "num_items"),
    ("", "preprocess: {inpaint_iteration: 5}\n", "preprocess.inpaint_iteration", "inpaint_iterations", "inpaint,"),
    ("", "output: {top: 3}\n", "output.top", "top_k", "images, top_k"),
]  # fmt: skip


@pytest.mark.parametrize("old, new, path, suggestion, allowed", NESTED_TYPOS)
def test_nested_typo_lists_that_sections_keys(
    tmp_path, capsys, old, new, path, suggestion, allowed
):
    text = GOOD.replace(old, new) if old else GOOD + new
    code, _, err = _exit_and_stderr(capsys, "validate", str(_write(tmp_path, text)))
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert f"cfg.yaml: {path}: unknown option; did you mean {suggestion!r}?" in err
    assert allowed in err
    assert "backend, sensor" not in err  # not the top-level keys


VALIDATE_CATCHES = [
    # (replace in GOOD / append, expected substrings): all of these used to pass validate and fail in run
    (("seed: 1}", "seed: 1, items: [snak_box]}"), ["scene.items", "'snak_box'", "did you mean 'snack_box'", "juice_bottle"]),
    (("seed: 1", "seed: -1"), ["scene.seed", "greater than or equal to 0", "got -1"]),
    ((None, "gripper: {force_min: 130, force_max: 20}\n"), ["cfg.yaml: gripper:", "force_min (130.0 N) must not exceed force_max (20.0 N)"]),
    ((None, "gripper: {min_opening: 0.2, max_opening: 0.1}\n"), ["cfg.yaml: gripper:", "min_opening (0.2 m) must be smaller than max_opening (0.1 m)"]),
    # review 35 D7: equal is refused too (a zero-width opening range)
    ((None, "gripper: {min_opening: 0.1, max_opening: 0.1}\n"), ["cfg.yaml: gripper:", "min_opening (0.1 m) must be smaller than max_opening (0.1 m)"]),
    ((None, "gripper: {force_max: 50}\n"), ["execute.force: 62.5 N is outside the gripper's force range 10.0-50.0 N"]),
    (("seed: 1}", "seed: 1, load: LOAD/missing.json}"), ["scene.load", "missing.json: scene file", "not found"]),
    (("seed: 1}", "seed: 1, load: LOAD}"), ["scene.load", "is a directory"]),
    (("seed: 1}", "seed: 1, load: LOAD/truncated.json}"), ["scene.load", "not valid JSON (truncated or corrupt?)"]),
    (("seed: 1}", "seed: 1, load: LOAD/wrong.json}"), ["scene.load", "not a gentlegrasp scene file"]),
    (("seed: 1}", "seed: 1, load: LOAD/unknown_item.json}"), ["scene.load", "unknown catalog item 'no_such_item'"]),
    (("seed: 1}", "seed: 1, load: LOAD/bad_pose.json}"), ["scene.load", "pose"]),
    # a scene file is held to the inline scene's limits, naming the file and the key path
    (("seed: 1}", "seed: 1, load: LOAD/many.json}"), ["scene.load: LOAD/many.json: items: List should have at most 20 items"]),
    (("seed: 1}", "seed: 1, load: LOAD/extra.json}"), ["scene.load: LOAD/extra.json: colour: unknown option", "Allowed: format, mode, seed, backend, items"]),
    (("seed: 1}", "seed: 1, load: LOAD/neg_seed.json}"), ["scene.load: LOAD/neg_seed.json: seed: Input should be greater than or equal to 0 (got -1)"]),
    (("seed: 1}", "seed: 1, load: LOAD/str_seed.json}"), ["scene.load: LOAD/str_seed.json: seed: Input should be a valid integer", "(got 'x')"]),
    (("seed: 1}", "seed: 1, load: LOAD/item_key.json}"), ["scene.load: LOAD/item_key.json: items[1].nme: unknown option; did you mean 'name'?"]),
    (("seed: 1}", "seed: 1, load: LOAD/unknown_item.json}"), ["LOAD/unknown_item.json: items[0].name: unknown catalog item 'no_such_item'"]),
    (("seed: 1}", "seed: 1, load: LOAD/not_rigid.json}"), ["LOAD/not_rigid.json: items[0].pose: the 3x3 block is not a rotation matrix"]),
    ((None, "scene: {seed: 1}\n"), ["duplicate key 'scene' at line 8 (first given at line 6)"]),
]  # fmt: skip


def _scene_files(folder: Path) -> None:
    good = {"format": "gentlegrasp.scene/1", "mode": "table", "seed": 0, "backend": "x",
            "items": [{"name": "snack_box", "pose": np.eye(4).tolist()}]}  # fmt: skip
    (folder / "good.json").write_text(json.dumps(good))
    (folder / "truncated.json").write_text(json.dumps(good)[:40])
    (folder / "wrong.json").write_text(json.dumps({"format": "something/else"}))
    (folder / "unknown_item.json").write_text(
        json.dumps({**good, "items": [{"name": "no_such_item", "pose": np.eye(4).tolist()}]})
    )
    (folder / "bad_pose.json").write_text(
        json.dumps({**good, "items": [{"name": "snack_box", "pose": [[1, 2], [3, 4]]}]})
    )
    (folder / "many.json").write_text(json.dumps({**good, "items": good["items"] * 500}))
    (folder / "extra.json").write_text(json.dumps({**good, "colour": "red"}))
    (folder / "neg_seed.json").write_text(json.dumps({**good, "seed": -1}))
    (folder / "str_seed.json").write_text(json.dumps({**good, "seed": "x"}))
    (folder / "item_key.json").write_text(
        json.dumps(
            {**good, "items": [*good["items"], {"nme": "snack_box", "pose": np.eye(4).tolist()}]}
        )
    )
    (folder / "not_rigid.json").write_text(
        json.dumps(
            {**good, "items": [{"name": "snack_box", "pose": np.diag([2.0, 1, 1, 1]).tolist()}]}
        )
    )


@pytest.mark.parametrize("edit, expected", VALIDATE_CATCHES)
def test_validate_catches_what_run_would_fail_on(tmp_path, capsys, edit, expected):
    scenes = tmp_path / "scenes"
    scenes.mkdir()
    _scene_files(scenes)
    old, new = edit
    text = GOOD.replace(old, new) if old else GOOD + new
    text = text.replace("LOAD", str(scenes))
    code, _, err = _exit_and_stderr(capsys, "validate", str(_write(tmp_path, text)))
    assert code == 2 and len(err.strip().splitlines()) == 1 and "Traceback" not in err
    for s in expected:
        s = s.replace("LOAD", str(scenes))
        assert s in err, f"{s!r} not in {err!r}"


@pytest.mark.parametrize(
    "force, gripper",
    [
        ("20", "{force_min: 20}"),  # at the gripper's lower bound
        ("40", "{force_max: 40}"),  # at its upper bound
        ("40", "{force_min: 40, force_max: 40}"),  # a one-value range
        ("10", "{}"),  # the default range's lower end, 10 N
        ("125", "{}"),  # and its upper end, 125 N
    ],
)
def test_validate_accepts_a_force_at_the_ends_of_the_gripper_range(
    tmp_path, capsys, force, gripper
):
    """Review 35 D7: the range is inclusive, force_min <= force <= force_max (every other case
    was far from the ends)."""
    text = GOOD.replace("force: 62.5", f"force: {force}") + f"gripper: {gripper}\n"
    code, out, err = run_main(["validate", _write(tmp_path, text)], capsys)
    assert (code, err) == (0, "") and "ok (backend=fake" in out


def test_validate_refuses_recorded_images_with_a_simulator(tmp_path, capsys):
    """`files` replays recordings: with a backend, run used only the first frame and executed a
    grasp planned on it in an unrelated simulated scene. validate (and so run) refuse it."""
    root = Path(__file__).resolve().parents[1]
    files = f"{{type: files, depth: {root / 'tests/data/real'}, intrinsics: {root / 'tests/data/real/intrinsics.json'}}}"
    text = GOOD.replace("{type: fake_cam, width: 64, height: 48}", files)
    code, _, err = _exit_and_stderr(capsys, "validate", str(_write(tmp_path, text)))
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert (
        "cfg.yaml: sensor.type: 'files' replays recorded images, which do not show the scene of backend 'fake'"
        in err
    )
    assert "`backend: {type: none}`" in err
    perception = text.replace("backend: {type: fake}", "backend: {type: none}")
    perception = perception.replace("execute: {force: 62.5}", "execute: {enabled: false}")
    main(["validate", str(_write(tmp_path, perception))])
    assert "ok (sensor=files" in capsys.readouterr().out


def test_validate_refuses_a_stiffness_scorer_without_an_estimator(registry):
    """stiffness_fge / stiffness_stability with no estimator passed validate and failed in run
    ("needs a stiffness map") after the simulation had started."""
    import gentlegrasp_fge.plugin
    from gentlegrasp.config import validate_config
    from gentlegrasp.errors import ConfigError

    registry.register_plugin(gentlegrasp_fge.plugin, name="fge-plugin")
    base = {"backend": {"type": "fake"}, "sensor": {"type": "fake_cam"}}
    for scorer in ("stiffness_fge", "stiffness_stability"):
        with pytest.raises(ConfigError) as e:
            validate_config(
                {**base, "scorer": {"type": scorer}}, source="c.yaml", registry=registry
            )
        assert str(e.value).startswith(
            f"c.yaml: scorer.type: {scorer!r} ranks grasps by a stiffness map, and the config has "
            "no estimator; add one"
        )
        ok = {**base, "estimator": {"type": "constant"}, "scorer": {"type": scorer}}
        validate_config(ok, source="c.yaml", registry=registry)
    validate_config({**base, "scorer": {"type": "fge"}}, source="c.yaml", registry=registry)


def test_run_refuses_a_scene_file_beyond_the_limits(tmp_path):
    """`run` checks scene.load before building anything (a 500-item scene file used to pass
    `validate` and hang `run` loading every item)."""
    from types import SimpleNamespace

    from gentlegrasp.errors import ConfigError
    from gentlegrasp.pipeline import Pipeline

    _scene_files(tmp_path)
    cfg = load_config(_write(tmp_path, GOOD))
    many = cfg.scene.model_copy(update={"load": str(tmp_path / "many.json")})  # not validated
    fake = SimpleNamespace(config=cfg.model_copy(update={"scene": many}), source="cfg.yaml")
    with pytest.raises(ConfigError) as e:
        Pipeline.scene_request(fake)  # what run calls before the backend's reset
    assert str(e.value) == (  # the 500 items are not echoed
        f"cfg.yaml: scene.load: {tmp_path / 'many.json'}: items: List should have at most 20 "
        "items after validation, not 500"
    )


def test_saved_scene_file_validates_and_runs(tmp_path, capsys):
    _scene_files(tmp_path)
    p = _write(tmp_path, GOOD.replace("seed: 1}", f"seed: 1, load: {tmp_path / 'good.json'}}}"))
    main(["validate", str(p)])
    assert "ok" in capsys.readouterr().out


def test_run_checks_the_output_folder_before_running(tmp_path, capsys, monkeypatch):
    import gentlegrasp.pipeline as pipeline_mod

    p = _write(tmp_path, GOOD)
    ran = []
    monkeypatch.setattr(
        pipeline_mod.Pipeline, "run", lambda self, **kw: ran.append(1) or pytest.fail("ran")
    )
    existing = tmp_path / "a_file"
    existing.write_text("keep me")
    for out, expected in [
        (existing, "exists and is not a folder"),
        (existing / "sub", "is a file, not a folder"),
    ]:
        code, _, err = _exit_and_stderr(capsys, "run", str(p), "--out", str(out))
        assert code == 2 and expected in err and f"--out {out}" in err, err
    assert existing.read_text() == "keep me" and not ran


def test_run_refuses_a_read_only_output_folder(tmp_path, unwritable, capsys, monkeypatch):
    """A folder nobody may write into (chattr +i, so also as root) is refused before the
    simulation starts, and nothing is created in it."""
    import gentlegrasp.pipeline as pipeline_mod

    p = _write(tmp_path, GOOD)
    ran = []
    monkeypatch.setattr(pipeline_mod.Pipeline, "run", lambda *a, **k: ran.append(1))
    code, _, err = _exit_and_stderr(capsys, "run", str(p), "--out", str(unwritable / "out"))
    assert code == 2 and f"--out {unwritable / 'out'}" in err and "cannot write in" in err, err
    assert not ran and list(unwritable.iterdir()) == []


@pytest.mark.skipif(not os.path.isdir("/sys/kernel"), reason="needs Linux sysfs")
def test_run_refuses_an_unwritable_output_folder_even_as_root(tmp_path, capsys):
    # sysfs refuses new folders for every user, root included
    p = _write(tmp_path, GOOD)
    code, out, err = _exit_and_stderr(capsys, "run", str(p), "--out", "/sys/kernel/gg_out")
    assert code == 2 and "cannot write in /sys/kernel" in err and "reset" not in out


def test_run_prints_progress_and_the_view_hint(tmp_path, capsys):
    p = _write(tmp_path, GOOD)
    out = tmp_path / "my out"
    main(["run", str(p), "--out", str(out)])
    printed = capsys.readouterr().out.splitlines()
    steps = [line.split()[0] for line in printed if line.startswith("  ")]
    assert steps == ["reset", "capture", "preprocess", "estimate", "score", "execute"]
    assert printed[-1] == f"view it: gentlegrasp view '{out}'"
    # written atomically: no temporary folder is left beside the output
    assert sorted(x.name for x in tmp_path.iterdir()) == ["cfg.yaml", "my out"]


def test_a_failed_write_leaves_nothing_half_written(tmp_path, capsys, monkeypatch):
    import gentlegrasp.pipeline as pipeline_mod

    def boom(*a, **k):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(pipeline_mod, "write_frame", boom)
    p = _write(tmp_path, GOOD)
    code, _, err = _exit_and_stderr(capsys, "run", str(p), "--out", str(tmp_path / "out"))
    assert code == 2 and "writing the results failed (No space left on device)" in err
    assert sorted(x.name for x in tmp_path.iterdir()) == ["cfg.yaml"]
    # into an existing folder: its old files stay as they were
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "result.json").write_text("old")
    code, _, err = _exit_and_stderr(capsys, "run", str(p), "--out", str(tmp_path / "out"))
    assert code == 2 and (tmp_path / "out" / "result.json").read_text() == "old"
    assert sorted(x.name for x in tmp_path.iterdir()) == ["cfg.yaml", "out"]
    assert [x.name for x in (tmp_path / "out").iterdir()] == ["result.json"]


class _BadLevel(StrictModel):
    level: float = 0.5  # no bounds: the factory's map can fall outside [0, 1]


class _FlatFromPlugin:
    def __init__(self, options: _BadLevel) -> None:
        self.level = options.level

    def estimate(self, frame):
        return StiffnessMap(np.full(frame.shape, self.level, np.float32), source="flat")


class _BadDataPlugin:
    @hookimpl
    def register_stiffness_estimators(self, register):
        register("flat", _FlatFromPlugin, config=_BadLevel)


def test_plugin_returning_bad_data_names_stage_plugin_and_distribution(tmp_path, capsys, registry):
    rec = PluginRecord(name="flat-plugin", distribution="gg-flat", version="1.2.3", module="m")
    registry.register_plugin(_BadDataPlugin(), record=rec)
    p = _write(tmp_path, GOOD.replace("{type: constant, value: 0.4}", "{type: flat, level: 1.5}"))
    code, _, err = _exit_and_stderr(capsys, "run", str(p), "--out", str(tmp_path / "out"))
    # a value the core refuses while the plugin builds its return value is a bad return: exit 1
    # like a wrong type or shape (docs/plugins.md, "What the core checks"), not bad input
    assert code == 1 and len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert err.startswith(
        "error: estimator 'flat' (plugin flat-plugin (gg-flat 1.2.3)) failed in "
        "estimator.estimate(): ValueError: StiffnessMap.values: values must lie in [0.0, 1.0]"
    ), err
    assert not (tmp_path / "out").exists()


def test_usage_errors_are_one_lower_case_line(capsys):
    code, _, err = _exit_and_stderr(capsys, "validate")
    assert code == 2 and err.startswith("error: Missing argument 'CONFIG'")
    assert len(err.strip().splitlines()) == 1 and "gentlegrasp validate --help" in err
    code, _, err = _exit_and_stderr(capsys, "no-such-command")
    assert code == 2 and err.startswith("error: No such command") and "Error" not in err


class _CrashingScorer:
    def score(self, frame, stiffness, gripper):
        raise RuntimeError("index bookkeeping went wrong")


class _CrashPlugin:
    @hookimpl
    def register_grasp_scorers(self, register):
        register("crashes", _CrashingScorer)


def test_plugin_bug_is_exit_1_and_traceback_on_request(tmp_path, capsys, registry, monkeypatch):
    registry.register_plugin(_CrashPlugin(), name="crash-plugin")
    p = _write(tmp_path, GOOD.replace("{type: highest}", "{type: crashes}"))
    code, _, err = _exit_and_stderr(capsys, "run", str(p), "--out", str(tmp_path / "out"))
    assert code == 1 and len(err.strip().splitlines()) == 1
    assert "scorer 'crashes' (plugin crash-plugin) failed in scorer.score(): RuntimeError" in err
    assert "GENTLEGRASP_TRACEBACK=1" in err and "Traceback" not in err
    monkeypatch.setenv("GENTLEGRASP_TRACEBACK", "1")
    code, _, err = _exit_and_stderr(capsys, "run", str(p), "--out", str(tmp_path / "out"))
    assert code == 1 and "Traceback" in err and "index bookkeeping went wrong" in err
    assert not (tmp_path / "out").exists()
