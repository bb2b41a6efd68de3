"""`evaluate stiffness --estimator`: any registered stiffness estimator (a third party's too)
gets Table-1 metrics in the same table as the checkpoints (review defect 2). The estimator
gets every sample as the pipeline's Frame (depth inpainted); `--estimator pix2stiffness` of a
checkpoint scores what `--checkpoint` scores; a failing plugin is one line naming it."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from _cli_helpers import run_main
from test_pix2pix_train import tiny_config, write_dataset

from gentlegrasp import StiffnessMap, hookimpl
from gentlegrasp.io import read_png
from gentlegrasp.plugins import get_registry
from gentlegrasp.preprocess import inpaint_depth
from gentlegrasp_pix2pix import train

torch.set_num_threads(1)

#: What the test estimators saw, per instance (the "recorder" keeps its frames here).
SEEN: list = []


class _Recorder:
    """Stiffness 0.4 everywhere; remembers every frame it was given."""

    def estimate(self, frame):
        SEEN.append(frame)
        return StiffnessMap(np.full(frame.shape, 0.4, np.float32), source="recorder")


class _Misbehaves:
    def __init__(self, how: str) -> None:
        self.how = how

    def estimate(self, frame):
        if self.how == "raise":
            raise RuntimeError("boom in estimate")
        if self.how == "valueerror":
            raise ValueError("cannot read this frame")
        if self.how == "exit0":  # review 29: exit status 0 and no output
            raise SystemExit(0)
        if self.how == "array":
            return np.zeros(frame.shape, np.float32)
        return StiffnessMap(np.zeros((4, 4), np.float32), source="small")  # "shape"


class _PeekGT:
    """Review 7's e_gt: returns the sample's ground truth without declaring that it needs it."""

    def estimate(self, frame):
        return StiffnessMap(frame.stiffness_gt.astype(np.float32), source="peek")


class _DeclaredRecorder(_Recorder):
    """The recorder as an oracle: it declares that it needs the ground truth."""

    needs_ground_truth = True


class _ReadsSample:
    """Review 9's e_file: reads the answer from the sample folder that ``meta`` named."""

    def estimate(self, frame):
        s = read_png(Path(frame.meta["sample"]) / "stiffness.png").astype(np.float32) / 255
        return StiffnessMap(s, source="file")


class _FactoryFails:
    def __init__(self) -> None:
        raise RuntimeError("no licence for this estimator")


class _TestPlugin:
    @hookimpl
    def register_stiffness_estimators(self, register):
        register("recorder", _Recorder)
        for how in ("raise", "valueerror", "array", "shape", "exit0"):
            register(f"bad_{how}", lambda how=how: _Misbehaves(how))
        register("factory_fails", _FactoryFails)
        register("peek_gt", _PeekGT)
        register("declared_recorder", _DeclaredRecorder)
        register("reads_sample", _ReadsSample)


@pytest.fixture(scope="module")
def setup(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("p2p_est")
    train_data = write_dataset(root / "train", n=4, seed=0)
    test_data = write_dataset(root / "test", n=5, seed=7)
    run = root / "run"
    train(train_data, run, tiny_config(n_epochs=1, n_epochs_decay=0), device="cpu", progress=False)
    (root / "p2s.yaml").write_text(f"{{type: pix2stiffness, checkpoint: {run}, device: cpu}}\n")
    return {"root": root, "test": test_data, "run": run}


@pytest.fixture
def plugin():
    reg = get_registry()
    reg.register_plugin(_TestPlugin(), name="evst-test")
    rec = reg.records["evst-test"]
    rec.distribution, rec.version = "gg-evst-test", "1.2.3"  # as an installed distribution
    SEEN.clear()
    try:
        yield reg
    finally:
        reg.unregister_plugin("evst-test")


def _cmd(data: Path, out: Path, *args: str) -> list[str]:
    return ["evaluate", "stiffness", "--data", str(data), "--out", str(out), "--device", "cpu",
            *args]  # fmt: skip


def _ok(argv: list[str], capsys) -> tuple[str, dict]:
    code, out, err = run_main(argv, capsys)
    assert code == 0, err
    return out, json.loads(
        (Path(argv[argv.index("--out") + 1]) / "stiffness_metrics.json").read_text()
    )


def test_pix2stiffness_as_an_estimator_scores_what_its_checkpoint_scores(setup, capsys):
    """Both read the same samples and preprocess them alike (the pipeline's inpainting, 100
    iterations, is the checkpoint's own); the estimator runs one frame at a time, so the
    checkpoint run at --batch-size 1 is the same arithmetic: equal to the last bit. At the
    default --batch-size 8 the CPU convolutions are oneDNN's instead of PyTorch's native ones
    (pix2stiffness uses those for batches of <= 2): equal up to float rounding."""
    out, rep = _ok(
        _cmd(setup["test"], setup["root"] / "o1", "--checkpoint", str(setup["run"]),
             "--batch-size", "1", "--estimator", str(setup["root"] / "p2s.yaml")),
        capsys,
    )  # fmt: skip
    ck, est = rep["results"]
    assert (ck["kind"], est["kind"], est["estimator"]) == ("checkpoint", "estimator", "p2s")
    assert ck["per_sample"] == est["per_sample"] and ck["metrics"] == est["metrics"]
    assert est["checkpoint"] == ck["checkpoint"] and est["item_median"] == ck["item_median"]
    assert est["stage"]["options"]["checkpoint"] == str(setup["run"])
    assert est["stage"]["options"]["resize"] == "resize"  # defaults filled in
    assert "checkpoint / estimator / baseline" in out and "│ p2s " in out
    _, rep8 = _ok(_cmd(setup["test"], setup["root"] / "o8", "--checkpoint", str(setup["run"])),
                  capsys)  # fmt: skip
    (ck8,) = rep8["results"]
    for k, v in est["metrics"].items():
        if isinstance(v, float):
            assert ck8["metrics"][k] == pytest.approx(v, abs=1e-3), k


def test_an_estimator_row_reads_the_depth_source_a_checkpoint_row_its_trained_depth(setup, capsys):
    """What `evaluate stiffness --help` says (review rev6 defect 5): a --checkpoint row reads
    the depth its model was trained on, an --estimator row the --depth-source depth (noisy by
    default); for a model trained on the ideal depth, --depth-source ideal makes the two rows
    equal to the last bit (at --batch-size 1)."""
    root = setup["root"]
    run = root / "run_ideal"
    train(root / "train", run, tiny_config(n_epochs=1, n_epochs_decay=0, depth_source="ideal"),
          device="cpu", progress=False)  # fmt: skip
    (root / "p_ideal.yaml").write_text(f"{{type: pix2stiffness, checkpoint: {run}, device: cpu}}\n")
    common = ("--checkpoint", str(run), "--batch-size", "1", "--estimator",
              str(root / "p_ideal.yaml"))  # fmt: skip
    _, rep = _ok(_cmd(setup["test"], root / "di_default", *common), capsys)
    ck, est = rep["results"]
    assert (ck["depth_source"], est["depth_source"]) == ("ideal", "noisy")
    assert ck["per_sample"] != est["per_sample"]  # not the same input: not the same numbers
    _, rep = _ok(_cmd(setup["test"], root / "di_ideal", *common, "--depth-source", "ideal"),
                 capsys)  # fmt: skip
    ck, est = rep["results"]
    assert (ck["depth_source"], est["depth_source"]) == ("ideal", "ideal")
    assert ck["per_sample"] == est["per_sample"] and ck["metrics"] == est["metrics"]
    code, out, _ = run_main(["evaluate", "stiffness", "--help"], capsys)
    help_text = " ".join(out.split())
    assert code == 0 and "for a model trained on the ideal depth give --depth-source ideal" in (
        help_text
    )


def test_inline_yaml_is_refused_with_a_line_saying_to_use_a_file(setup, capsys):
    """The help says a YAML file, not inline YAML, as `evaluate grasps` takes it (rev6 defect
    5): before, the mapping was looked up as an estimator name."""
    for value in ("{type: constant, value: 0.4}", "c={type: constant}"):
        code, out, err = run_main(
            _cmd(setup["test"], setup["root"] / "inl", "--estimator", value), capsys
        )
        assert code == 2 and "Traceback" not in out + err and err.count("\n") == 1, err
        assert err.startswith(f"error: --estimator {value}: inline YAML is not taken; write "
                              "the mapping to a YAML file and give its path"), err  # fmt: skip
        assert not (setup["root"] / "inl").exists()
    code, out, _ = run_main(["evaluate", "stiffness", "--help"], capsys)
    assert code == 0 and "(not inline YAML)" in " ".join(out.split())


def _plain_rmse(data: Path, value: float) -> tuple[float, float]:
    """Mean per-image RMSE and the item-pixel RMSE of a constant map (a float32 stiffness, as
    a StiffnessMap holds it), from the PNGs alone."""
    value = float(np.float32(value))
    gts = [
        read_png(d / "stiffness.png").astype(np.float64)
        for d in sorted((data / "samples").iterdir())
    ]
    per = [np.sqrt(np.mean((g - 255.0 * value) ** 2)) for g in gts]
    items = np.concatenate([g[g > 0] for g in gts])
    return float(np.mean(per)), float(np.sqrt(np.mean((items - 255.0 * value) ** 2)))


def test_a_third_party_estimator_gets_the_pipelines_frame_and_table_1_metrics(
    setup, plugin, capsys
):
    data = setup["test"]
    (setup["root"] / "c4.yaml").write_text("{type: constant, value: 0.4}\n")
    out, rep = _ok(
        _cmd(data, setup["root"] / "o2", "--estimator", "recorder", "--estimator",
             str(setup["root"] / "c4.yaml"), "--estimator", "oracle=ground_truth"),
        capsys,
    )  # fmt: skip
    rec, c4, oracle = rep["results"]
    assert [r["estimator"] for r in rep["results"]] == ["recorder", "c4", "oracle"]
    want_rmse, want_items = _plain_rmse(data, 0.4)
    for r in (rec, c4):
        assert r["metrics"]["rmse"] == pytest.approx(want_rmse, rel=1e-9)
        assert r["metrics"]["rmse_items"] == pytest.approx(want_items, rel=1e-9)
        assert r["n"] == 5 and r["input"] == "frame" and r["depth_source"] == "noisy"
    assert oracle["metrics"]["rmse"] == pytest.approx(0.0, abs=1e-4)
    assert oracle["metrics"]["mssim"] == pytest.approx(1.0)
    assert rec["stage"] == {
        "label": "recorder", "type": "recorder", "plugin": "evst-test",
        "distribution": "gg-evst-test", "version": "1.2.3", "options": {}, "oracle": False,
        "truth": [],
    }  # fmt: skip
    assert oracle["stage"]["oracle"] is True and "│ oracle (oracle) " in out
    assert c4["stage"]["options"] == {"value": 0.4}
    assert [b["baseline"] for b in rep["baselines"]] == ["zeros"]  # no checkpoint: no median
    assert "no checkpoint records it" in out and "│ recorder " in out
    # the frames: what a simulated sensor gives the pipeline's estimator, depth inpainted
    meta = json.loads((data / "dataset.json").read_text())
    dirs = sorted((data / "samples").iterdir())
    assert len(SEEN) == 5
    for f, d in zip(SEEN, dirs, strict=True):
        raw = read_png(d / "depth_noisy.png")
        depth = raw.astype(np.float32) * np.float32(0.001)
        depth[raw == 0] = np.nan
        assert np.isnan(depth).any() and not np.isnan(f.depth).any()
        np.testing.assert_array_equal(f.depth, inpaint_depth(depth, iterations=100))
        np.testing.assert_array_equal(f.rgb, read_png(d / "rgb.png"))
        # the ground truth only for an oracle (needs_ground_truth; review 7 defect 4), the
        # noise-free depth and the answer's meta keys too (review 9 defect 2)
        assert f.segmentation is None and f.stiffness_gt is None and f.depth_ideal is None
        assert f.intrinsics.to_dict() == meta["intrinsics"]
        np.testing.assert_array_equal(f.T_world_cam, np.eye(4))  # meta.json has no pose
        assert f.meta == {"index": json.loads((d / "meta.json").read_text())["index"]}
    # --depth-source ideal: depth.png is the frame's depth
    SEEN.clear()
    _ok(_cmd(data, setup["root"] / "o3", "--estimator", "recorder", "--depth-source", "ideal",
             "--max-samples", "2"), capsys)  # fmt: skip
    assert len(SEEN) == 2
    ideal = read_png(dirs[0] / "depth.png").astype(np.float32) * np.float32(0.001)
    np.testing.assert_array_equal(SEEN[0].depth, ideal)


def test_an_undeclared_estimator_reading_the_truth_is_refused(setup, plugin, capsys):
    """Before (review 7 defect 4) it scored RMSE 0.00, MSSIM 1.0000 as a real method."""
    out = setup["root"] / "peek"
    code, _, err = run_main(_cmd(setup["test"], out, "--estimator", "peek_gt"), capsys)
    assert code == 1, err
    line = err.strip()
    assert "\n" not in line and line.startswith("error: estimator 'peek_gt' (plugin evst-test")
    assert "AttributeError: 'NoneType' object has no attribute 'astype'" in line
    assert "needs_ground_truth = True" in line
    assert not (out / "stiffness_metrics.json").exists()


def test_only_an_oracle_gets_the_answer_in_meta_and_the_ideal_depth(
    setup, plugin, tmp_path, capsys
):
    """Review 9 defect 2: every estimator got ``meta['sample']`` (the sample folder, which
    holds stiffness.png: the reviewer's e_file scored RMSE 0.00 unlabelled), ``meta['items']``
    (names and world poses: e_meta's item RMSE 5.56 against pix2stiffness's 41.31), the
    scene's seed and ``depth_ideal``. Now only a declared oracle does; a plugin reading the
    folder is refused in one line that says why, and --depth-source ideal still makes the
    noise-free depth *the* depth."""
    import shutil

    data = tmp_path / "data"
    shutil.copytree(setup["test"], data)
    dirs = sorted((data / "samples").iterdir())
    for d in dirs:  # what `generate` writes too
        m = json.loads((d / "meta.json").read_text())
        m["items"] = [{"name": "sponge", "pose": np.eye(4).tolist()}]
        (d / "meta.json").write_text(json.dumps(m))
    code, _, err = run_main(_cmd(data, tmp_path / "f", "--estimator", "reads_sample"), capsys)
    line = err.strip()
    assert code == 1 and "\n" not in line and "Traceback" not in line, err
    assert line.startswith("error: estimator 'reads_sample' (plugin evst-test"), line
    assert f"failed in estimator.estimate() on {dirs[0]}: KeyError: 'sample'" in line
    assert line.endswith("(Frame.meta['sample'] withheld: the ground truth goes only to a stage "
                         "whose factory says needs_ground_truth = True, an oracle; "
                         "docs/plugins.md)"), line  # fmt: skip
    assert not (tmp_path / "f" / "stiffness_metrics.json").exists()
    _, rep = _ok(
        _cmd(data, tmp_path / "o", "--estimator", "recorder", "--estimator", "declared_recorder",
             "--max-samples", "2"),
        capsys,
    )  # fmt: skip
    plain, oracle = SEEN[:2], SEEN[2:]
    truth = [r["stage"]["truth"] for r in rep["results"]]
    assert truth == [[], ["stiffness_gt", "segmentation", "depth_ideal"]]
    for f, g, d in zip(plain, oracle, dirs[:2], strict=True):
        assert f.depth_ideal is None and f.stiffness_gt is None and f.segmentation is None
        assert set(f.meta) == {"index"}  # no sample, items or seed
        ideal = read_png(d / "depth.png").astype(np.float32) * np.float32(0.001)
        np.testing.assert_array_equal(g.depth_ideal, ideal)
        assert g.meta["sample"] == str(d) and g.meta["items"][0]["name"] == "sponge"
        assert "seed" in g.meta and g.segmentation is not None and g.stiffness_gt is not None
    SEEN.clear()
    _ok(_cmd(data, tmp_path / "i", "--estimator", "recorder", "--depth-source", "ideal",
             "--max-samples", "1"), capsys)  # fmt: skip
    ideal = read_png(dirs[0] / "depth.png").astype(np.float32) * np.float32(0.001)
    np.testing.assert_array_equal(SEEN[0].depth, ideal)
    assert SEEN[0].depth_ideal is None


@pytest.mark.parametrize(
    ("name", "code", "tail"),
    [
        ("bad_raise", 1, "failed in estimator.estimate() on {s}: RuntimeError: boom in estimate "
         "(a bug in the plugin? GENTLEGRASP_TRACEBACK=1 shows where)"),
        ("bad_valueerror", 2, "failed in estimator.estimate() on {s}: ValueError: cannot read "
         "this frame"),
        ("bad_exit0", 1, "failed in estimator.estimate() on {s}: SystemExit: 0 (a bug in the "
         "plugin? GENTLEGRASP_TRACEBACK=1 shows where)"),
        ("bad_array", 1, ": estimate() returned ndarray, expected StiffnessMap ({s})"),
        ("bad_shape", 1, ": estimate() returned a (4, 4) stiffness map for a (40, 40) frame ({s})"),
        ("factory_fails", 1, "failed in its factory: RuntimeError: no licence for this estimator (a "
         "bug in the plugin? GENTLEGRASP_TRACEBACK=1 shows where)"),
    ],
)  # fmt: skip
def test_a_failing_plugin_is_one_line_naming_it(setup, plugin, capsys, name, code, tail):
    out = setup["root"] / f"x_{name}"
    got, stdout, err = run_main(_cmd(setup["test"], out, "--estimator", f"b={name}"), capsys)
    assert got == code, err
    assert "Traceback" not in stdout + err and err.count("\n") == 1, err
    who = f"error: --estimator b: estimator {name!r} (plugin evst-test (gg-evst-test 1.2.3))"
    sample = setup["test"] / "samples" / "000000"
    assert err.strip() == who + ("" if tail.startswith(":") else " ") + tail.format(s=sample)
    assert not out.exists()  # nothing written


def test_bad_estimator_values_are_refused_before_anything_runs(setup, plugin, capsys):
    base = _cmd(setup["test"], setup["root"] / "x", "--checkpoint", str(setup["run"]))
    for args, want in (
        (["--estimator", "nosuch"], "--estimator: unknown stiffness estimator 'nosuch'"),
        (["--estimator", "constant", "--estimator", "constant"],
         "--estimator: label 'constant' given twice; name them apart with LABEL=VALUE"),
        (["--estimator", str(setup["root"] / "bad.yaml")], "bad.yaml: value"),
    ):  # fmt: skip
        (setup["root"] / "bad.yaml").write_text("{type: constant, value: 2}\n")
        code, out, err = run_main([*base, *args], capsys)
        assert code == 2 and "Traceback" not in out + err, err
        assert err.startswith("error: ") and err.count("\n") == 1 and want in err, err
        assert not (setup["root"] / "x").exists()


@pytest.mark.parametrize("kind", ["fifo", "loop"])
def test_a_meta_json_that_is_a_pipe_or_a_link_loop_is_not_missing(setup, tmp_path, capsys, kind):
    """Review 23 D9: ``is_file()`` took a FIFO (or a link loop) for a missing meta.json and fell
    back to dataset.json's intrinsics (rc 0); now it is the file-kind line of every reader."""
    import os
    import shutil

    data = tmp_path / "data"
    shutil.copytree(setup["test"], data)
    meta = sorted((data / "samples").iterdir())[1] / "meta.json"
    meta.unlink()
    if kind == "fifo":
        os.mkfifo(meta)
        want = "not a regular file (a device or pipe?), expected a sample metadata file"
    else:
        meta.symlink_to("meta.json")
        want = "a broken symbolic link (or a link loop), expected a sample metadata file"
    code, _, err = run_main(_cmd(data, tmp_path / "o", "--estimator", "constant"), capsys)
    line = err.strip()
    assert code == 2 and "\n" not in line and f"{meta}: {want}" in line, err
    assert not (tmp_path / "o" / "stiffness_metrics.json").exists()


@pytest.mark.parametrize(
    ("where", "key", "value", "want"),
    [
        ("meta", "fx", "250", 'fx: expected a positive finite number, got "250"'),  # JSON: 42 D8
        ("meta", "width", 40.9, "width: expected a positive whole number of pixels (an int), "
         "got 40.9"),
        ("dataset", "height", 40.0, "height: expected a positive whole number of pixels (an "
         "int), got 40.0"),
        ("dataset", "cy", None, "cy: expected a finite number, got null"),
    ],
)  # fmt: skip
def test_bad_intrinsics_of_a_sample_are_one_line_naming_the_file(
    setup, tmp_path, capsys, where, key, value, want
):
    """Review 41 D6: ``CameraIntrinsics.from_dict`` ran int() / float() first, so a meta.json
    with fx "250" or a width of 40.9 (truncated to 40) was taken; now it is as strict as the
    constructor and the line names the file the intrinsics came from and the key."""
    import shutil

    data = tmp_path / "data"
    shutil.copytree(setup["test"], data)
    info = json.loads((data / "dataset.json").read_text())
    if where == "meta":
        path = sorted((data / "samples").iterdir())[0] / "meta.json"
        meta = json.loads(path.read_text())
        meta["intrinsics"] = {**info["intrinsics"], key: value}
        path.write_text(json.dumps(meta))
    else:
        path = data / "dataset.json"
        info["intrinsics"][key] = value
        path.write_text(json.dumps(info))
    code, _, err = run_main(_cmd(data, tmp_path / "o", "--estimator", "constant"), capsys)
    line = err.strip()
    assert code == 2 and "\n" not in line and "Traceback" not in line, err
    assert line.endswith(f"{path}: intrinsics: CameraIntrinsics.{want}"), line
    assert not (tmp_path / "o" / "stiffness_metrics.json").exists()


@pytest.mark.parametrize(("value", "kind"), [(None, "null"), ([], "an array")])
def test_a_null_intrinsics_in_meta_json_is_said_not_taken_from_dataset_json(
    setup, tmp_path, capsys, value, kind
):
    """Review 42 D8: ``"intrinsics": null`` in a sample's meta.json said "no camera intrinsics
    (neither meta.json nor dataset.json has an 'intrinsics' mapping)" though dataset.json has
    one: the null shadowed it. The sample's own key is its own (a fallback would give it the
    first sample's camera unsaid), so the line names meta.json and what it holds."""
    import shutil

    data = tmp_path / "data"
    shutil.copytree(setup["test"], data)
    assert isinstance(json.loads((data / "dataset.json").read_text())["intrinsics"], dict)
    path = sorted((data / "samples").iterdir())[0] / "meta.json"
    meta = json.loads(path.read_text())
    meta["intrinsics"] = value
    path.write_text(json.dumps(meta))
    code, _, err = run_main(_cmd(data, tmp_path / "o", "--estimator", "constant"), capsys)
    line = err.strip()
    assert code == 2 and "\n" not in line and "Traceback" not in line, err
    assert line.endswith(
        f"{path}: intrinsics: CameraIntrinsics: expected a mapping of width, height, fx, fy, "
        f"cx, cy, got {kind}"
    ), line
