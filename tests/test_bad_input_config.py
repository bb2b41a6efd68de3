"""Fuzz corpus: hostile configs and invocations of `validate` and `run` never crash, hang or lie.

Every case must exit with status 2 and print exactly one line on stderr that starts with
``error:``, names the file (or option) and the key, and carries no traceback. Most cases run
in-process (fast); the ones that used to hang or blow the stack (billion laughs, deep nesting,
/dev/zero, huge files and numbers) also run in a subprocess under a timeout, which is the "does
not hang" check (a generous bound, not a speed assertion).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from _cli_helpers import FAKE_RUN_YAML

import gentlegrasp.plugins as plugins_mod
from gentlegrasp.cli import main

GOOD = FAKE_RUN_YAML + "execute: {force: 62.5}\n"


def laughs(levels: int = 9) -> str:
    """The "billion laughs": each level aliases the previous one 9 times (9**levels strings)."""
    lines = ['l0: &l0 ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]']
    for i in range(1, levels):
        lines.append(f"l{i}: &l{i} [" + ", ".join([f"*l{i - 1}"] * 9) + "]")
    return (
        "\n".join(lines)
        + f"\nbackend: {{type: fake}}\nsensor: {{type: fake_cam}}\nscorer: *l{levels - 1}\n"
    )


def sub(old: str, new: str) -> str:
    assert old in GOOD, old
    return GOOD.replace(old, new)


SCENE = "scene: {mode: table, seed: 1}"

# (id, file content (str or bytes), substrings the one-line message must contain)
CORPUS: list[tuple[str, str | bytes, list[str]]] = [
    # --- the file itself
    ("empty", "", ["sensor: required option is missing"]),
    ("only-comments", "# nothing here\n", ["sensor: required option is missing"]),
    ("top-level-list", "- a\n- b\n", ["top level must be a mapping"]),
    ("top-level-scalar", "hello\n", ["top level must be a mapping", "str"]),
    ("binary", b"\x00\xff\xfe\x89PNG\r\n", ["not a UTF-8 text file"]),
    ("nul-char", GOOD + "\x00\n", ["YAML syntax error", "line 7"]),
    ("tab-indent", "backend:\n\ttype: fake\n", ["YAML syntax error", "line 2"]),
    ("unclosed-flow", sub("{type: fake}", "{type: fake"), ["YAML syntax error at line"]),
    ("unclosed-quote", sub("{type: fake}", '{type: "fake}'), ["YAML syntax error"]),
    ("two-documents", GOOD + "---\nbackend: {type: fake}\n", ["YAML syntax error", "single document"]),
    ("python-tag", GOOD + "x: !!python/object/apply:os.system [ls]\n", ["YAML syntax error", "python/object"]),
    ("unhashable-key", GOOD + "? [a, b]\n: 1\n", ["line 7"]),
    ("duplicate-top-key", GOOD + "backend: {type: other}\n", ["duplicate key 'backend' at line 7 (first given at line 1)"]),
    ("duplicate-nested-key", sub("{force: 62.5}", "{force: 62.5, force: 20}"), ["duplicate key 'force' at line 6"]),
    ("billion-laughs", laughs(), ["expands to more than 100000 values through aliases"]),
    ("recursive-alias", GOOD + "x: &a [*a]\n", ["recursive alias at line 7"]),
    ("deep-flow", "backend: " + "[" * 200 + "]" * 200 + "\n", ["nested deeper than 32 levels at line 1"]),
    ("deep-block", "".join("  " * i + f"k{i}:\n" for i in range(60)) + "  " * 60 + "v\n", ["nested deeper than 32 levels at line"]),
    ("huge-file", GOOD + "#" * (1 << 20) + "\n", ["larger than the 1 MiB allowed for a config file"]),
    ("many-values", "backend: [" + ",".join(["1"] * 300_000) + "]\n", ["more than 100000 values"]),
    ("huge-int", sub("seed: 1", "seed: " + "9" * 6000), ["invalid value in the config file: an integer of 6000 digits; expected at most 4300 digits"]),
    ("bad-date", sub("seed: 1", "seed: 2001-13-45"), ["invalid value in the config file"]),
    # --- sections and stages
    ("sensor-seed-negative", GOOD.replace("sensor: {type: fake_cam, width: 64, height: 48}", "sensor: {type: sr305, width: 64, height: 48, seed: -5}"), ["sensor.seed: Input should be greater than or equal to 0 (got -5)"]),
    ("sensor-seed-huge", GOOD.replace("sensor: {type: fake_cam, width: 64, height: 48}", "sensor: {type: sr305, seed: 4294967296}"), ["sensor.seed: Input should be less than or equal to 4294967295"]),
    ("number-key", GOOD + "1: 2\n", ["key 1 is not a name; keys must be strings (allowed here: backend, sensor"]),
    ("null-key-in-stage", sub("{type: fake}", "{type: fake, ~: 3}"), ["backend: key None is not a name"]),
    ("merge-key-unknown", sub("{type: fake}", "{type: fake, <<: {a: 1}}"), ["backend: 'fake' takes no options, got ['a']"]),
    ("unknown-section", GOOD + "scorr: {type: x}\n", ["scorr: unknown option; did you mean 'scorer'?"]),
    ("stage-is-string", sub("backend: {type: fake}", "backend: fake"), ["backend: expected a mapping of options (allowed: type)"]),
    ("stage-is-list", sub("backend: {type: fake}", "backend: [fake]"), ["backend: expected a mapping"]),
    ("stage-no-type", sub("backend: {type: fake}", "backend: {}"), ["backend.type: required option is missing"]),
    ("stage-type-null", sub("backend: {type: fake}", "backend: {type: null}"), ["backend.type: Input should be a valid string"]),
    ("stage-type-number", sub("backend: {type: fake}", "backend: {type: 123}"), ["backend.type: Input should be a valid string"]),
    ("stage-type-empty", sub("backend: {type: fake}", "backend: {type: ''}"), ["backend.type: unknown backend ''", "Registered: fake"]),
    ("stage-type-huge", sub("{type: fake}", "{type: " + "x" * 200_000 + "}"), ["backend.type: unknown backend 'xxxx", "..."]),
    ("estimator-typo", sub("type: constant", "type: constnt"), ["estimator.type", "did you mean 'constant'?"]),
    ("estimator-option-typo", sub("value: 0.4", "valeu: 0.4"), ["estimator.valeu: unknown option; did you mean 'value'? Allowed: value (estimator 'constant', plugin gentlegrasp.estimators (gentlegrasp "]),
    ("estimator-nan", sub("value: 0.4", "value: .nan"), ["estimator.value", "(got nan)"]),
    ("estimator-inf", sub("value: 0.4", "value: .inf"), ["estimator.value", "less than or equal to 1"]),
    ("estimator-huge-string", sub("value: 0.4", "value: " + "y" * 100_000), ["estimator.value", "valid number", "..."]),
    ("sensor-width-text", sub("width: 64", "width: wide"), ["sensor.width", "valid integer"]),
    ("options-to-optionless", sub("{type: highest}", "{type: highest, depth: 3}"), ["scorer: 'highest' takes no options"]),
    # --- scene
    ("scene-is-list", sub(SCENE, "scene: [1, 2]"), ["scene: expected a mapping of options (allowed: mode, items"]),
    ("scene-mode", sub("mode: table", "mode: floor"), ["scene.mode", "'table' or 'bin'", "'floor'"]),
    ("scene-items-string", sub("seed: 1}", "seed: 1, items: snack_box}"), ["scene.items", "valid list"]),
    ("scene-items-unknown", sub("seed: 1}", "seed: 1, items: [snak_box]}"), ["scene.items", "did you mean 'snack_box'?"]),
    ("scene-items-null", sub("seed: 1}", "seed: 1, items: [null]}"), ["scene.items[0]", "valid string"]),
    ("scene-items-too-many", sub("seed: 1}", "seed: 1, items: [" + ", ".join(["snack_box"] * 21) + "]}"), ["scene.items", "at most 20"]),
    ("scene-num-items-0", sub("seed: 1}", "seed: 1, num_items: 0}"), ["scene.num_items", "greater than or equal to 1"]),
    ("scene-num-items-huge", sub("seed: 1}", "seed: 1, num_items: 1000000000}"), ["scene.num_items", "less than or equal to 20"]),
    ("scene-seed-negative", sub("seed: 1", "seed: -1"), ["scene.seed", "got -1"]),
    ("scene-seed-huge", sub("seed: 1", "seed: 1099511627776"), ["scene.seed", "less than or equal to 4294967295"]),
    ("scene-seed-text", sub("seed: 1", "seed: abc"), ["scene.seed", "valid integer"]),
    ("scene-split", sub("seed: 1}", "seed: 1, split: test}"), ["scene.split", "'train' or 'unknown'"]),
    ("scene-load-missing", sub("seed: 1}", "seed: 1, load: SCENES/absent.json}"), ["scene.load", "absent.json: scene file", "not found"]),
    ("scene-load-folder", sub("seed: 1}", "seed: 1, load: SCENES}"), ["scene.load", "is a directory"]),
    ("scene-load-device", sub("seed: 1}", "seed: 1, load: /dev/zero}"), ["scene.load", "/dev/zero: not a regular file"]),
    ("scene-load-truncated", sub("seed: 1}", "seed: 1, load: SCENES/truncated.json}"), ["scene.load", "not valid JSON (truncated or corrupt?)"]),
    ("scene-load-deep", sub("seed: 1}", "seed: 1, load: SCENES/deep.json}"), ["scene.load", "nested too deeply"]),
    ("scene-load-wrong-format", sub("seed: 1}", "seed: 1, load: SCENES/config.yaml}"), ["scene.load", "not valid JSON"]),
    ("scene-load-not-a-scene", sub("seed: 1}", "seed: 1, load: SCENES/other.json}"), ["scene.load", "not a gentlegrasp scene file"]),
    # --- gripper, execute, output, preprocess
    ("gripper-force-order", GOOD + "gripper: {force_min: 130, force_max: 20}\n", ["gripper: force_min (130.0 N) must not exceed force_max (20.0 N)"]),
    ("gripper-opening-order", GOOD + "gripper: {min_opening: 0.2}\n", ["gripper: min_opening (0.2 m) must be smaller than max_opening (0.14 m)"]),
    ("gripper-negative", GOOD + "gripper: {finger_width: -0.01}\n", ["gripper.finger_width", "greater than 0"]),
    ("gripper-typo", GOOD + "gripper: {fingr_width: 0.01}\n", ["gripper.fingr_width: unknown option; did you mean 'finger_width'?"]),
    ("force-outside-gripper", GOOD + "gripper: {force_max: 40}\n", ["execute.force: 62.5 N is outside the gripper's force range 10.0-40.0 N"]),
    ("execute-force-high", sub("force: 62.5", "force: 500"), ["execute.force", "less than or equal to 125"]),
    ("execute-force-text", sub("force: 62.5", "force: strong"), ["execute.force", "valid number", "'strong'"]),
    ("execute-typo", sub("force: 62.5", "forse: 62.5"), ["execute.forse: unknown option; did you mean 'force'? Allowed: enabled, force."]),
    ("execute-enabled-text", sub("force: 62.5", "enabled: maybe"), ["execute.enabled", "valid boolean"]),
    ("execute-is-number", sub("execute: {force: 62.5}", "execute: 5"), ["execute: expected a mapping of options (allowed: enabled, force)"]),
    ("output-top-k-0", GOOD + "output: {top_k: 0}\n", ["output.top_k", "greater than or equal to 1"]),
    ("preprocess-iterations-0", GOOD + "preprocess: {inpaint_iterations: 0}\n", ["preprocess.inpaint_iterations", "greater than or equal to 1"]),
]  # fmt: skip


@pytest.fixture(autouse=True)
def _use_fake_registry(registry, monkeypatch):
    monkeypatch.setattr(plugins_mod, "_REGISTRY", registry)


@pytest.fixture
def scenes(tmp_path: Path) -> Path:
    d = tmp_path / "scenes"
    d.mkdir()
    good = {"format": "gentlegrasp.scene/1", "mode": "table", "seed": 0,
            "items": [{"name": "snack_box", "pose": np.eye(4).tolist()}]}  # fmt: skip
    (d / "truncated.json").write_text(json.dumps(good)[:30])
    (d / "deep.json").write_text("[" * 5000 + "]" * 5000)
    (d / "config.yaml").write_text(GOOD)
    (d / "other.json").write_text('{"format": "gentlegrasp.result/1"}')
    return d


def _write(folder: Path, content: str | bytes, scenes: Path) -> Path:
    p = folder / "cfg.yaml"
    if isinstance(content, str):
        p.write_text(content.replace("SCENES", str(scenes)), encoding="utf-8")
    else:
        p.write_bytes(content)
    return p


def _one_error(capsys, args: list[str]) -> str:
    with pytest.raises(SystemExit) as e:
        main(args)
    out = capsys.readouterr()
    err = out.err
    assert e.value.code == 2, (e.value.code, out.out, err)
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("error: ") and len(lines[0]) < 1500, lines[0][:300]
    return lines[0]


def test_corpus_is_large_and_ids_unique():
    assert len(CORPUS) >= 40 and len({c[0] for c in CORPUS}) == len(CORPUS)


@pytest.mark.timeout(30)
@pytest.mark.parametrize("command", ["validate", "run"])
@pytest.mark.parametrize("case, content, expected", CORPUS, ids=[c[0] for c in CORPUS])
def test_hostile_config(tmp_path, capsys, scenes, command, case, content, expected):
    cfg = _write(tmp_path, content, scenes)
    out = tmp_path / "out"
    args = [command, str(cfg)] + (["--out", str(out), "--no-execute"] if command == "run" else [])
    line = _one_error(capsys, args)
    assert str(cfg) in line  # names the file
    for s in expected:
        assert s in line, f"{s!r} not in {line!r}"
    assert not out.exists()  # nothing half-written


INVOCATIONS: list[tuple[str, list[str], list[str]]] = [
    ("validate-no-arg", ["validate"], ["Missing argument 'CONFIG'", "gentlegrasp validate --help"]),
    ("validate-two-args", ["validate", "a.yaml", "b.yaml"], ["unexpected extra argument"]),
    ("validate-missing", ["validate", "TMP/absent.yaml"], ["absent.yaml: config file not found"]),
    ("validate-folder", ["validate", "TMP"], ["is a directory, expected a config file"]),
    ("validate-empty-path", ["validate", ""], ["Invalid value for 'CONFIG': empty path"]),
    ("run-empty-out", ["run", "TMP/good.yaml", "--out", ""], ["Invalid value for '--out': empty path"]),
    ("run-blank-out", ["run", "TMP/good.yaml", "--out", "  "], ["Invalid value for '--out': empty path"]),
    ("validate-dev-zero", ["validate", "/dev/zero"], ["/dev/zero: not a regular file"]),
    ("validate-nul-in-path", ["validate", "a\x00b.yaml"], ["Invalid value for 'CONFIG'", "NUL byte"]),
    ("validate-long-path", ["validate", "x" * 5000 + ".yaml"], ["xxx...", "cannot read the config file"]),
    ("run-no-out", ["run", "TMP/good.yaml"], ["Missing option '--out'"]),
    ("run-out-is-file", ["run", "TMP/good.yaml", "--out", "TMP/good.yaml"], ["--out", "exists and is not a folder"]),
    ("run-out-under-file", ["run", "TMP/good.yaml", "--out", "TMP/good.yaml/sub"], ["--out", "is a file, not a folder"]),
    ("run-unknown-flag", ["run", "TMP/good.yaml", "--out", "TMP/o", "--fast"], ["No such option '--fast'", "gentlegrasp run --help"]),
    ("unknown-command", ["vaildate", "x"], ["No such command 'vaildate'"]),
]  # fmt: skip


@pytest.mark.timeout(30)
@pytest.mark.parametrize("case, args, expected", INVOCATIONS, ids=[c[0] for c in INVOCATIONS])
def test_hostile_invocation(tmp_path, capsys, case, args, expected):
    (tmp_path / "good.yaml").write_text(GOOD)
    line = _one_error(capsys, [a.replace("TMP", str(tmp_path)) for a in args])
    for s in expected:
        assert s in line, f"{s!r} not in {line!r}"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["good.yaml"]


@pytest.mark.parametrize("kind", ["loop", "dangling"])
def test_config_behind_a_broken_link_says_so(tmp_path, capsys, kind):
    """A symlink loop or dangling link was reported as "config file not found" although the
    name exists; the same for a scene.load path."""
    link = tmp_path / "cfg.yaml"
    if kind == "loop":
        link.symlink_to(tmp_path / "other.yaml")
        (tmp_path / "other.yaml").symlink_to(link)
    else:
        link.symlink_to(tmp_path / "gone.yaml")
    line = _one_error(capsys, ["validate", str(link)])
    assert f"{link}: a broken symbolic link (or a link loop), expected a config file" in line
    (tmp_path / "good.yaml").write_text(GOOD.replace(SCENE, f"scene: {{load: {link}}}"))
    line = _one_error(capsys, ["validate", str(tmp_path / "good.yaml")])
    assert f"scene.load: {link}: a broken symbolic link (or a link loop)" in line


# ------------------------------------------------------------------ the same in a subprocess
REPO = Path(__file__).resolve().parent.parent
CODE_PATH = os.pathsep.join(
    str(REPO / d)
    for d in ("core", "plugins/stiffness_pix2pix", "plugins/grasp_fge", "plugins/backend_pybullet", "plugins/backend_mujoco")
)  # fmt: skip
HANG_PRONE = [
    "billion-laughs",
    "recursive-alias",
    "deep-flow",
    "deep-block",
    "huge-file",
    "huge-int",
]


@pytest.mark.parametrize("case", [*HANG_PRONE, "/dev/zero"])
def test_hang_prone_inputs_finish_in_a_subprocess(tmp_path, case):
    if case.startswith("/"):
        cfg = Path(case)
    else:
        content = next(c[1] for c in CORPUS if c[0] == case)
        cfg = _write(tmp_path, content, tmp_path)
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join([CODE_PATH, os.environ.get("PYTHONPATH", "")]),
    }
    for args in (["validate", str(cfg)], ["run", str(cfg), "--out", str(tmp_path / "o")]):
        r = subprocess.run(
            [sys.executable, "-m", "gentlegrasp.cli", *args],
            capture_output=True, text=True, env=env, timeout=60,
        )  # fmt: skip
        assert r.returncode == 2, r.stderr[-2000:]
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith(f"error: {cfg}: "), r.stderr[-2000:]
        assert not (tmp_path / "o").exists()
