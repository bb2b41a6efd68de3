"""`gentlegrasp evaluate grasps` end to end on PyBullet: what it writes, that every scorer sees
the same scenes, SIGKILL + restart (with another worker count) gives the uninterrupted summary,
and bad input fails with one clear line, exit 2, nothing written or overwritten."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from test_out_lock import read_only  # noqa: F401 (the fixture, used by name)

from gentlegrasp.cli import main
from gentlegrasp.evaluation import run_evaluation
from gentlegrasp.evaluation._cli import build_args
from gentlegrasp.io import read_png
from gentlegrasp.world import item_names

REQUIRED = {
    "scene", "seed", "mode", "backend", "scorer", "estimator", "item", "success", "slipped",
    "dropped", "reason", "l_c_mm", "l_g_mm", "predicted_closure_mm", "deformation_rate_pct",
    "mean_of_stiffness",
}  # fmt: skip


def _configs(tmp: Path) -> list[str]:
    (tmp / "fge8.yaml").write_text("{type: fge, orientations: 8}\n")
    (tmp / "eq8_8.yaml").write_text("{type: eq8, orientations: 8}\n")
    return ["--scorer", str(tmp / "fge8.yaml"), "--scorer", str(tmp / "eq8_8.yaml")]


def _argv(tmp: Path, out: Path, *extra: str) -> list[str]:
    return [
        "evaluate", "grasps", "--backend", "pybullet", "--mode", "single", "--scenes", "3",
        *_configs(tmp), "--estimator", "ground_truth", "--size", "96", "--no-progress",
        "--out", str(out), *extra,
    ]  # fmt: skip


def _spawn(argv: list[str]) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "gentlegrasp.cli", *argv],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _attempts(out: Path) -> list[dict]:
    rows = [json.loads(line) for line in (out / "attempts.jsonl").read_text().splitlines()]
    for r in rows:
        r.pop("seconds")  # timing is the only thing allowed to differ
    return rows


@pytest.fixture(scope="module")
def reference_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("ev")
    out = tmp / "ref"
    p = _spawn(_argv(tmp, out))
    stdout, stderr = p.communicate(timeout=280)
    assert p.returncode == 0, stderr
    return tmp, out, stdout


def test_writes_records_summary_and_figures(reference_run):
    tmp, out, stdout = reference_run
    rows = _attempts(out)
    assert len(rows) == 3 * 2
    for r in rows:
        assert set(r) >= REQUIRED
        assert r["success"] == (r["reason"] == "ok")
        if r["deformation_rate_pct"] is not None:
            assert not r["slipped_closing"] and r["l_c_mm"] > 0  # lift slip comes after l_g
            assert r["deformation_rate_pct"] == pytest.approx(
                100 * (r["l_c_mm"] - r["l_g_mm"]) / r["l_c_mm"]
            )
    # paired: both scorers on the same three scenes, the unknown items in catalog order
    by = {s: [(r["scene"], r["seed"], r["item"]) for r in rows if r["scorer"] == s]
          for s in ("fge8", "eq8_8")}  # fmt: skip
    assert by["fge8"] == by["eq8_8"]
    assert [it for _, _, it in by["fge8"]] == item_names("unknown")[:3]
    summary = json.loads((out / "summary.json").read_text())
    assert [(c["scorer"], c["estimator"]) for c in summary["configs"]] == [
        ("fge8", "ground_truth"),
        ("eq8_8", "ground_truth"),
    ]
    wtl = summary["configs"][1]["vs_first"]["mean_of_stiffness"]
    assert sum(wtl.values()) == 3
    md = (out / "summary.md").read_text()
    assert "| fge8 | ground_truth (oracle) | 3 |" in md  # handed the ground truth
    assert [c["oracle"] for c in summary["configs"]] == [["estimator"], ["estimator"]]
    assert (out / "summary.csv").read_text().startswith("scorer,estimator,item,statistic")
    for fig in ("figure8.png", "figure6.png"):
        assert read_png(out / fig).ndim == 3
    assert "s per attempt" in stdout
    run = json.loads((out / "run.json").read_text())["runs"][-1]
    assert run["attempts_run"] == 6 and run["wall_s"] > 0


@pytest.mark.slow
def test_sigkill_and_restart_resume_to_the_uninterrupted_summary(reference_run):
    tmp, ref, _ = reference_run
    cut = tmp / "cut"
    p = _spawn(_argv(tmp, cut))
    deadline = time.time() + 120
    while time.time() < deadline and not (cut / "scenes" / "000000.json").exists():
        time.sleep(0.02)
    p.send_signal(signal.SIGKILL)
    p.wait()
    done = sorted((cut / "scenes").glob("*.json"))
    assert 0 < len(done) < 3, "the kill should land mid-run"
    first = done[0].read_bytes()
    p = _spawn(_argv(tmp, cut, "--workers", "2"))
    stdout, stderr = p.communicate(timeout=280)
    assert p.returncode == 0, stderr
    assert f"resuming, {len(done)}/3 scenes already done" in stdout
    assert done[0].read_bytes() == first  # kept, not redone
    assert (cut / "summary.json").read_bytes() == (ref / "summary.json").read_bytes()
    assert _attempts(cut) == _attempts(ref)


def _fails(argv: list[str], capsys) -> str:
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 2
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err
    return err


def test_bad_input_is_refused_clearly(tmp_path, capsys):
    out = tmp_path / "o"
    base = ["evaluate", "grasps", "--backend", "pybullet", "--out", str(out)]
    err = _fails([*base, "--scorer", "fgee"], capsys)
    assert "--scorer: unknown grasp scorer 'fgee'; did you mean 'fge'" in err
    assert "Presets: fge, eq8, rerank, stability" in err
    err = _fails([*base, "--scorer", "fge", "--estimator", "pix2stifness"], capsys)
    assert "unknown stiffness estimator 'pix2stifness'; did you mean 'pix2stiffness'" in err
    bad = tmp_path / "bad.yaml"
    bad.write_text("{type: fge, orientatons: 8}\n")
    err = _fails([*base, "--scorer", str(bad)], capsys)
    assert f"{bad}: orientatons: unknown option; did you mean 'orientations'" in err
    bad.write_text("{type: fge, orientations: 8\n")
    assert "YAML syntax error" in _fails([*base, "--scorer", str(bad)], capsys)
    bad.write_text("{type: stiffness_fge, rerank: sometimes}\n")
    assert "rerank" in _fails([*base, "--scorer", str(bad)], capsys)
    err = _fails([*base, "--scorer", "fge", "--scenes", "0"], capsys)
    assert err == "error: --scenes: expected 1-1000000, got 0"
    t0 = time.perf_counter()  # was a silent hang of minutes (one stat per asked-for scene)
    err = _fails([*base, "--scorer", "fge", "--scenes", "1000000000"], capsys)
    assert err == "error: --scenes: expected 1-1000000, got 1000000000"
    assert time.perf_counter() - t0 < 5
    err = _fails([*base, "--scorer", "fge", "--seed", "-1"], capsys)  # was a ValueError traceback
    assert err == "error: --seed: expected an integer >= 0, got -1"
    for opt, value in (("--bin-items", "3"), ("--cap", "2")):  # were ignored in single mode
        err = _fails([*base, "--scorer", "fge", opt, value], capsys)
        assert err.startswith(f"error: {opt}: only for --mode clutter"), err
    bad.write_text("{type: pix2stiffness, checkpoint: nowhere.safetensors}\n")
    err = _fails([*base, "--scorer", "fge", "--estimator", str(bad)], capsys)
    assert "nowhere.safetensors" in err  # found when the stages are built: the run is undone
    assert not out.exists()  # nothing was written for bad input
    (out).mkdir()
    (out / "notes.txt").write_text("mine")
    assert "holds no manifest.json" in _fails([*base, "--scorer", "fge"], capsys)
    assert (out / "notes.txt").read_text() == "mine"


def test_every_bad_stage_is_reported_at_once(tmp_path, capsys):
    """Two bad --scorer files, a bad --estimator and a bad --backend: one line names all four
    (before: only the first, so a user fixed them one run at a time), exit 2, nothing written."""
    out = tmp_path / "o"
    a, b = tmp_path / "a.yaml", tmp_path / "b.yaml"
    a.write_text("{type: fge, orientatons: 8}\n")
    b.write_text("{type: nosuch}\n")
    argv = ["evaluate", "grasps", "--backend", "pybulet", "--out", str(out), "--scorer", str(a),
            "--scorer", "stability", "--scorer", str(b), "--estimator", "pix2stifness"]  # fmt: skip
    err = _fails(argv, capsys)
    assert len(err.splitlines()) == 1, err
    wanted = [f"error: {a}: orientatons: unknown option", f"{b}: type: unknown grasp scorer 'nosuch'",
              "--estimator: unknown stiffness estimator 'pix2stifness'",
              "--backend: unknown backend 'pybulet'"]  # fmt: skip
    at = [err.find(w) for w in wanted]
    assert at[0] == 0 and all(x > y for x, y in zip(at[1:], at, strict=False)), (at, err)
    assert not out.exists()


def test_a_label_given_twice_is_reported_with_the_other_bad_values(tmp_path, capsys):
    """Review 41 D3: a repeated label is a bad --scorer / --estimator value, yet it was
    checked only once every value had parsed, so it came on the next run, after the user had
    fixed the --backend. Now it is in the same line, in the order of the options."""
    out = tmp_path / "o"
    argv = ["evaluate", "grasps", "--backend", "nope", "--scorer", "a=fge", "--scorer", "a=eq8",
            "--estimator", "constant", "--estimator", "constant", "--out", str(out)]  # fmt: skip
    assert _fails(argv, capsys) == (
        "error: --scorer: label 'a' given twice; name them apart with LABEL=VALUE; "
        "--estimator: label 'constant' given twice; name them apart with LABEL=VALUE; "
        "--backend: unknown backend 'nope'. Registered: mujoco, pybullet. Or give a YAML file "
        "{type: NAME, ...options}."
    )
    # review 42 D7: a value that does not parse has its label too (LABEL=, a YAML file's
    # stem): the unknown scorer and the repeated label are both in the line
    err = _fails([*argv[:3], "pybullet", "--scorer", "a=fge", "--scorer", "a=fgx",
                  "--out", str(out)], capsys)  # fmt: skip
    assert err.startswith("error: --scorer: unknown grasp scorer 'fgx'"), err
    assert (
        err.endswith("; --scorer: label 'a' given twice; name them apart with LABEL=VALUE")
        and len(err.splitlines()) == 1
    ), err
    err = _fails([*argv[:3], "pybullet", "--scorer", "a=fge", "--scorer", str(tmp_path / "a.yaml"),
                  "--scorer", "b=fge", "--out", str(out)], capsys)  # fmt: skip
    assert err == (
        f"error: {tmp_path / 'a.yaml'}: config file not found; "
        "--scorer: label 'a' given twice; name them apart with LABEL=VALUE"
    ), err
    assert not out.exists()


def test_joined_stage_errors_read_as_one_sentence_with_the_hint_once(tmp_path, capsys):
    """Review 39 D5: the joined line read `...stability. Or give a YAML file {type: NAME,
    ...options}.; --estimator: ...`, the hint three times and `.;` between the parts. Now no
    part ends in `.` before its `; `, and the hint comes once, at the end."""
    argv = ["evaluate", "grasps", "--backend", "pybulet", "--scorer", "stabilty", "--estimator",
            "pix2stifness", "--out", str(tmp_path / "o"), "--scenes", "1"]  # fmt: skip
    assert _fails(argv, capsys) == (
        "error: --scorer: unknown grasp scorer 'stabilty'; did you mean 'stability'? "
        "Registered: fge, stiffness_fge, stiffness_stability. Presets: fge, eq8, rerank, "
        "stability; --estimator: unknown stiffness estimator 'pix2stifness'; did you mean "
        "'pix2stiffness'? Registered: constant, ground_truth, pix2stiffness; --backend: unknown "
        "backend 'pybulet'; did you mean 'pybullet'? Registered: mujoco, pybullet. Or give a "
        "YAML file {type: NAME, ...options}."
    )
    # one bad name alone keeps its own hint
    one = _fails([*argv[:3], "pybullet", argv[4], "fge", *argv[6:]], capsys)
    assert one == (
        "error: --estimator: unknown stiffness estimator 'pix2stifness'; did you mean "
        "'pix2stiffness'? Registered: constant, ground_truth, pix2stiffness. Or give a YAML "
        "file {type: NAME, ...options}."
    )


def test_joined_strips_the_trailing_dot_of_each_part_but_the_last():
    from gentlegrasp.errors import YAML_HINT, ConfigError, joined

    errs = [ConfigError("a: bad."), ConfigError(f"b: bad. {YAML_HINT}"), ConfigError("c: bad.")]
    hint = YAML_HINT.removesuffix(".")
    assert str(joined(errs)) == f"a: bad; b: bad. {hint}; c: bad."  # one hint: in place
    errs.append(ConfigError(f"d: worse? {YAML_HINT}"))
    assert str(joined(errs)) == f"a: bad; b: bad; c: bad; d: worse? {YAML_HINT}"


def test_cap_is_bounded_like_scenes(tmp_path, capsys):
    """Was: `--mode clutter --cap 100000000` was taken, and an episode whose scorer finds no
    grasp captured and estimated the unchanged bin again until killed (40 s and counting)."""
    out = tmp_path / "o"
    base = ["evaluate", "grasps", "--backend", "pybullet", "--mode", "clutter", "--scorer", "fge",
            "--out", str(out)]  # fmt: skip
    for value in ("100000000", "201", "0"):
        t0 = time.perf_counter()
        err = _fails([*base, "--cap", value], capsys)
        assert err == f"error: --cap: expected 1-200 attempts per episode, got {value}"
        assert time.perf_counter() - t0 < 5
    assert not out.exists()
    from gentlegrasp.evaluation._cli import build_args

    for cap in (1, 200):  # the bounds themselves are taken
        assert build_args(backend="pybullet", scorers=["fge"], estimators=["constant"],
                          mode="clutter", cap=cap).cap == cap  # fmt: skip


def test_workers_is_bounded_as_generate_and_oversubscription_warns(tmp_path, capsys, monkeypatch):
    """Was: `--workers 100000` was taken silently and started min(workers, scenes) processes
    (7 torch workers on 2 cores: 19.7 s against 6 s; with --scenes 1000, 1000 processes)."""
    from gentlegrasp._workers import max_local_workers
    from gentlegrasp.evaluation import _runner

    out = tmp_path / "o"
    base = ["evaluate", "grasps", "--backend", "pybullet", "--scorer", "fge", "--out", str(out)]
    top = max_local_workers()
    for value in ("100000", str(top + 1), "0"):
        err = _fails([*base, "--workers", value], capsys)
        assert err == f"error: --workers: expected 1-{top}, got {value}"
    assert not out.exists()

    class Stop(Exception):
        pass

    started = []

    def pool(args, out, todo, workers, advance, ident):
        started.append(workers)
        raise Stop

    monkeypatch.setattr(_runner, "usable_cpus", lambda: 2)
    monkeypatch.setattr(_runner, "_run_pool", pool)
    lines = []
    args = build_args(backend="pybullet", scorers=["fge"], estimators=["constant"], scenes=5)
    with pytest.raises(Stop):
        run_evaluation(args, tmp_path / "e", workers=top, progress=False, echo=lines.append)
    assert started == [5]  # min(workers, scenes), as before
    assert lines == [
        f"warning: --workers {top}: 5 worker processes on 2 CPU(s); they share the CPUs (the "
        "results are the same, the wall time longer: --workers 2 is usually fastest)"
    ]
    lines.clear()
    with pytest.raises(Stop):  # no warning where the CPUs suffice
        run_evaluation(args, tmp_path / "f", workers=2, progress=False, echo=lines.append)
    assert started == [5, 2] and lines == []


def test_a_damaged_scene_file_is_named_not_reported_as_ctrl_c(reference_run, tmp_path, capsys):
    """A 0-byte .npz made NumPy raise EOFError, which click turned into "aborted", exit 130;
    a corrupt .json gave a JSONDecodeError traceback. Now: one line naming the file, exit 2,
    before any work, and nothing in the folder changes."""
    import shutil

    tmp, ref, _ = reference_run
    for name, damage in (("000001.npz", b""), ("000002.json", b'{"attempts": [')):
        cut = tmp_path / name
        shutil.copytree(ref, cut)
        (cut / "scenes" / name).write_bytes(damage)
        before = {p: p.read_bytes() for p in sorted(cut.rglob("*")) if p.is_file()}
        err = _fails(_argv(tmp, cut), capsys)
        assert err.startswith(f"error: {cut / 'scenes' / name}: damaged scene file ("), err
        assert f"delete {cut / 'scenes' / name.replace('.npz', '.json')}" in err
        assert len(err.splitlines()) == 1
        assert {p: p.read_bytes() for p in sorted(cut.rglob("*")) if p.is_file()} == before


def test_an_eof_error_from_a_command_is_an_error_not_an_abort(capsys):
    """click turns any EOFError into Abort ("aborted", exit 130: a Ctrl-C); one that a
    command raises while reading data is an error line, exit 2, instead."""
    import click

    from gentlegrasp.cli import cli

    @click.command("eof-probe")
    def probe() -> None:
        raise EOFError("No data left in file")

    cli.add_command(probe)
    try:
        err = _fails(["eof-probe"], capsys)
    finally:
        cli.commands.pop("eof-probe")
    assert err.startswith("error: unexpected end of a file while reading it (No data left"), err
    assert "aborted" not in err


def test_the_resume_scan_lists_the_folder_instead_of_one_stat_per_scene(tmp_path, monkeypatch):
    """Which scenes are done comes from one listing of scenes/, not from 10^6 is_file()
    calls (10^9 scenes hung for minutes before --scenes was capped)."""
    from gentlegrasp.evaluation import _runner, run_evaluation
    from gentlegrasp.evaluation._cli import build_args

    args = build_args(backend="pybullet", scorers=["fge"], estimators=["ground_truth"],
                      scenes=1_000_000, size=64)  # fmt: skip
    calls = []
    real = Path.is_file

    def is_file(p: Path) -> bool:
        if p.suffix == ".json" and p.parent.name == "scenes":
            calls.append(p)
        return real(p)

    class Stop(Exception):
        pass

    def stop(_args):
        raise Stop

    monkeypatch.setattr(Path, "is_file", is_file)
    monkeypatch.setattr(_runner, "build_stages", stop)  # the scan is done; no scene runs
    with pytest.raises(Stop):
        run_evaluation(args, tmp_path / "e", progress=False, echo=lambda *_: None)
    assert len(calls) < 10


def test_a_folder_made_with_other_arguments_is_refused(reference_run, capsys):
    tmp, ref, _ = reference_run
    before = {p: p.read_bytes() for p in sorted(ref.rglob("*")) if p.is_file()}
    err = _fails(_argv(tmp, ref, "--seed", "1"), capsys)
    assert (
        "holds an evaluation made with other arguments (--seed: folder has 0, command asks 1)"
        in err
    )
    argv = _argv(tmp, ref)
    (tmp / "fge8.yaml").write_text("{type: fge, orientations: 4}\n")  # same path, new content
    err = _fails(argv, capsys)
    assert "other arguments (--scorer:" in err
    after = {p: p.read_bytes() for p in sorted(ref.rglob("*")) if p.is_file()}
    assert after == before


def test_a_resume_names_the_command_line_options(tmp_path, capsys):
    """Review 22: a resume with another --bin-items said "other arguments (num_items: ...)",
    the internal key. The folder's manifest is written by hand (nothing runs)."""
    from gentlegrasp.evaluation import EVAL_FORMAT, build_args

    base = ["--backend", "pybullet", "--scorer", "fge", "--estimator", "constant"]
    kw = dict(backend="pybullet", scorers=["fge"], estimators=["constant"], mode="clutter")
    was = build_args(**kw, scenes=1, num_items=3, cap=4, contact_source="depth", size=96)
    out = tmp_path / "e"
    out.mkdir()
    manifest = {"format": EVAL_FORMAT, "args": was.identity()}
    (out / "manifest.json").write_text(json.dumps(manifest))
    argv = ["evaluate", "grasps", *base, "--mode", "clutter", "--scenes", "1", "--cap", "4"]
    argv += ["--size", "96", "--contact-source", "depth", "--out", str(out)]
    err = _fails([*argv, "--bin-items", "4"], capsys)
    assert "other arguments (--bin-items: folder has 3, command asks 4); use another --out" in err
    err = _fails([*argv, "--bin-items", "3", "--force", "50"], capsys)
    assert "other arguments (--force: folder has 62.5, command asks 50.0)" in err


def test_every_identity_key_with_an_option_is_mapped_to_it():
    """ARG_OPTIONS against the command's own click parameters (name -> first flag)."""
    from gentlegrasp.evaluation import EvalArgs, build_args
    from gentlegrasp.evaluation._cli import grasps_cmd
    from gentlegrasp.evaluation._runner import ARG_OPTIONS

    flags = {p.name: p.opts[0] for p in grasps_cmd.params if p.opts[0].startswith("--")}
    keys = build_args(backend="pybullet", scorers=["fge"], estimators=["constant"]).identity()
    assert isinstance(keys, dict) and set(ARG_OPTIONS) <= set(keys)
    for key in keys:
        if key in ARG_OPTIONS:
            assert ARG_OPTIONS[key] == flags[key], key
        else:  # no option: the key itself is shown
            assert key not in flags, key
    assert EvalArgs.__dataclass_fields__.keys() >= set(keys)


def test_clutter_run_reports_episodes_consistent_with_its_attempts(tmp_path, capsys):
    out = tmp_path / "c"
    (tmp_path / "fge8.yaml").write_text("{type: fge, orientations: 8}\n")
    main([
        "evaluate", "grasps", "--backend", "pybullet", "--mode", "clutter", "--scenes", "1",
        "--bin-items", "2", "--cap", "2", "--scorer", str(tmp_path / "fge8.yaml"),
        "--estimator", "ground_truth", "--size", "96", "--no-progress", "--out", str(out),
    ])  # fmt: skip
    rows = _attempts(out)
    assert 1 <= len(rows) <= 2 and all(r["mode"] == "clutter" for r in rows)
    scene = json.loads((out / "scenes" / "000000.json").read_text())
    (ep,) = scene["episodes"]
    assert len(ep["initial"]) == 2 and scene["items"] == ep["initial"]
    k = json.loads((out / "summary.json").read_text())["configs"][0]["clutter"]
    assert k["attempts_per_item"]["value"] == len(rows) / 2
    assert k["failed_attempts"]["value"] == sum(not r["success"] for r in rows)
    assert k["items_picked"] == sum(len(r["picked"]) for r in rows)
    assert k["items_left"] == 2 - k["items_picked"] - k["items_fell_out"]
    if k["items_left"]:
        assert len(rows) == 2 and k["episodes_at_cap"] == 1
        assert "left" in (out / "summary.md").read_text()
    assert "## Clutter episodes" in (out / "summary.md").read_text()
    assert read_png(out / "figure6.png").ndim == 3


def test_a_clutter_stability_run_gives_every_estimator_its_own_episode(tmp_path):
    """Review 36 D1: ``stability`` reads the map, so in clutter its oracle and blind rows are
    episodes of their own (before, both were the first estimator's, relabelled and marked
    ``reused_outcome``); ``fge``, stiffness-blind, is still run once and reused."""
    out = tmp_path / "c"
    main([
        "evaluate", "grasps", "--backend", "pybullet", "--mode", "clutter", "--scenes", "1",
        "--bin-items", "2", "--cap", "2", "--scorer", "stability", "--scorer", "fge",
        "--estimator", "ground_truth", "--estimator", "constant", "--size", "64",
        "--no-progress", "--out", str(out),
    ])  # fmt: skip
    rows = _attempts(out)
    stab = [r for r in rows if r["scorer"] == "stability"]
    assert {r["estimator"] for r in stab} == {"ground_truth", "constant"}
    assert not any(r["reused_outcome"] for r in stab)
    eps = json.loads((out / "scenes" / "000000.json").read_text())["episodes"]
    assert [bool(e.get("reused")) for e in eps if e["scorer"] == "stability"] == [False, False]
    fge = [r for r in rows if r["scorer"] == "fge" and r["estimator"] == "constant"]
    assert fge and all(r["reused_outcome"] for r in fge)


def test_the_core_owns_the_evaluate_group_and_plugins_join_it():
    import click

    from gentlegrasp.cli import cli
    from gentlegrasp.evaluation._cli import evaluate_group
    from gentlegrasp.plugins import get_registry

    assert cli.commands["evaluate"] is evaluate_group  # the core's, before any plugin loads
    root = click.Group("root")
    root.add_command(evaluate_group)
    get_registry().add_commands(root)  # what the root command does on first use
    assert root.commands["evaluate"] is evaluate_group
    assert {"grasps", "stiffness"} <= set(evaluate_group.commands)


def test_a_third_party_scorer_is_evaluated_like_the_bundled_ones(tmp_path, capsys):
    from conftest import HighestPointScorer

    from gentlegrasp import hookimpl
    from gentlegrasp.plugins import get_registry

    class ThirdParty:
        @hookimpl
        def register_grasp_scorers(self, register):
            register("highest_point", HighestPointScorer)

    reg = get_registry()
    reg.register_plugin(ThirdParty(), name="third-party-test")
    try:
        out = tmp_path / "tp"
        (tmp_path / "fge8.yaml").write_text("{type: fge, orientations: 8}\n")
        main([
            "evaluate", "grasps", "--backend", "pybullet", "--scenes", "1", "--size", "96",
            "--scorer", str(tmp_path / "fge8.yaml"), "--scorer", "highest_point",
            "--estimator", "constant", "--no-progress", "--out", str(out),
        ])  # fmt: skip
    finally:
        reg.unregister_plugin("third-party-test")
    rows = _attempts(out)
    assert [r["scorer"] for r in rows] == ["fge8", "highest_point"]
    assert rows[1]["grasp"] is not None and rows[1]["reason"] in (
        "ok", "unreachable", "no_contact", "slipped", "dropped", "sim_unstable", "backend_error",
    )  # fmt: skip


def test_a_new_out_in_a_read_only_folder_is_one_line(tmp_path, capsys, request):
    """Was (review12 #3): `evaluate grasps --out RO/new` with RO read-only ended in a
    PermissionError traceback from the mkdir, exit 1; `train` and `evaluate stiffness` gave
    one line. Now the same line (`pipeline.check_out_dir`'s write probe), exit 2, nothing made."""
    parent = tmp_path / "ro"
    parent.mkdir()
    request.getfixturevalue("read_only")(parent)
    out = parent / "new"
    err = _fails(["evaluate", "grasps", "--backend", "pybullet", "--mode", "single", "--scenes",
                  "1", "--scorer", "fge", "--size", "64", "--no-progress", "--out", str(out)],
                 capsys)  # fmt: skip
    assert err.startswith(f"error: --out {out}: cannot write in {parent} ("), err
    assert err.endswith("); choose a writable folder") and "\n" not in err, err
    assert not out.exists()


def test_the_split_follows_the_items_and_a_contradiction_is_refused(tmp_path, capsys):
    """Review 19 D7: `--item water_bottle` (a train item) under the default `--split unknown`
    ran and was reported as the unknown split, while a config with the same is refused. Now
    the items' own split is the run's, and an explicit --split that contradicts them is one
    line, exit 2."""
    from gentlegrasp.evaluation import build_args

    def split_of(**kw):
        return build_args(backend="pybullet", scorers=["fge"], estimators=["constant"], **kw).split

    assert split_of(split=None, items=["water_bottle"]) == "train"
    assert split_of(split=None, items=["snack_box"]) == "unknown"
    assert split_of(split=None) == "unknown"
    assert split_of(split="train", items=["water_bottle"]) == "train"
    out = tmp_path / "o"
    base = ["evaluate", "grasps", "--backend", "pybullet", "--scorer", "fge"]
    err = _fails([*base, "--item", "water_bottle", "--split", "unknown", "--out", out], capsys)
    assert err == (
        "error: --split unknown: --item water_bottle is a train item; give --split train, or "
        "leave --split out (the items' own split is used)"
    )
    assert not out.exists()
    # review 22: "is a unknown item"
    err = _fails([*base, "--item", "snack_box", "--split", "train", "--out", out], capsys)
    assert err == (
        "error: --split train: --item snack_box is an unknown item; give --split unknown, or "
        "leave --split out (the items' own split is used)"
    )
    assert not out.exists()
