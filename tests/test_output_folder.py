"""Whole output folders (`gentlegrasp.io.output_folder`, used by `run`, `demo`, `items add` and
`detect`): built next to OUT and swapped in at the end, so an error, Ctrl-C or SIGTERM leaves OUT
as it was and no hidden temporary folder; a rerun leaves no stale file of the earlier output; the
new folder's mode follows the umask; a folder that is not an earlier output is never replaced."""

from __future__ import annotations

import errno
import json
import os
import signal
import stat
from pathlib import Path

import pytest
from _catalog_helpers import EXAMPLES
from _cli_helpers import FAKE_RUN_YAML

from gentlegrasp.cli import main
from gentlegrasp.errors import Terminated, UserError
from gentlegrasp.io import output_folder

GOOD = FAKE_RUN_YAML


def _cli(capsys: pytest.CaptureFixture[str], *argv: object) -> tuple[int, str, str]:
    capsys.readouterr()
    with pytest.raises(SystemExit) as e:
        main([str(a) for a in argv])
        raise SystemExit(0)
    cap = capsys.readouterr()
    return e.value.code, cap.out, cap.err


def _listing(folder) -> dict[str, bytes]:
    return {
        str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()
    }


def _siblings(folder) -> list[str]:
    return sorted(p.name for p in folder.parent.iterdir() if p.name != folder.name)


@pytest.fixture
def world(registry, monkeypatch, tmp_path):
    import gentlegrasp.plugins as plugins_mod

    monkeypatch.setattr(plugins_mod, "_REGISTRY", registry)
    (tmp_path / "cfg.yaml").write_text(GOOD)
    (tmp_path / "out").mkdir()  # holds only the outputs, so that no temporary folder hides
    return tmp_path


# ------------------------------------------------------------------------------- the helper
def test_output_folder_swaps_in_and_drops_stale_files(tmp_path):
    out = tmp_path / "o"
    with output_folder(out, markers=("r.json",)) as tmp:
        (tmp / "r.json").write_text("1")
        (tmp / "stale.png").write_text("x")
        assert not out.exists()  # nothing at OUT until the block ends
    assert _listing(out) == {"r.json": b"1", "stale.png": b"x"}
    with output_folder(out, markers=("r.json",)) as tmp:
        (tmp / "r.json").write_text("2")
    assert _listing(out) == {"r.json": b"2"}  # before: stale.png stayed
    assert sorted(p.name for p in tmp_path.iterdir()) == ["o"]


@pytest.mark.parametrize("how", ["error", "ctrl-c", "sigterm"])
def test_output_folder_leaves_out_as_it_was(tmp_path, how):
    out = tmp_path / "o"
    out.mkdir()
    (out / "r.json").write_text("old")
    before = signal.getsignal(signal.SIGTERM)
    with (
        pytest.raises((OSError, KeyboardInterrupt, Terminated)),
        output_folder(out, markers=("r.json",)) as tmp,
    ):
        (tmp / "r.json").write_text("new")
        if how == "error":
            raise OSError(errno.ENOSPC, "No space left on device")
        if how == "ctrl-c":
            raise KeyboardInterrupt
        os.kill(os.getpid(), signal.SIGTERM)  # before: killed the process, tmp left behind
        signal.sigtimedwait([], 0)  # let the handler run (it raises)
    assert _listing(out) == {"r.json": b"old"}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["o"]
    assert signal.getsignal(signal.SIGTERM) == before  # restored


def test_output_folder_refuses_a_folder_that_is_no_earlier_output(tmp_path):
    (tmp_path / "home").mkdir()
    (tmp_path / "home" / "thesis.tex").write_text("years of work")
    with (
        pytest.raises(UserError, match=r"--out .*home: not an earlier output .*thesis.tex"),
        output_folder(tmp_path / "home", markers=("r.json",)),
    ):
        pytest.fail("must not start")
    assert (tmp_path / "home" / "thesis.tex").read_text() == "years of work"


@pytest.mark.parametrize("mask", [0o022, 0o027, 0o002])
def test_output_folder_mode_follows_the_umask(tmp_path, mask):
    old = os.umask(mask)
    try:
        with output_folder(tmp_path / "o") as tmp:
            (tmp / "f").write_text("x")
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "o").stat().st_mode) == 0o777 & ~mask  # before: 0o700


def test_output_folder_keeps_the_mode_of_the_folder_it_replaces(tmp_path):
    (tmp_path / "o").mkdir()
    os.chmod(tmp_path / "o", 0o750)
    with output_folder(tmp_path / "o") as tmp:
        (tmp / "f").write_text("x")
    assert stat.S_IMODE((tmp_path / "o").stat().st_mode) == 0o750


def test_output_folder_replaces_the_target_of_a_link(tmp_path):
    (tmp_path / "real").mkdir()
    (tmp_path / "real" / "r.json").write_text("old")
    (tmp_path / "link").symlink_to(tmp_path / "real")
    with output_folder(tmp_path / "link", markers=("r.json",)) as tmp:
        (tmp / "r.json").write_text("new")
    assert (tmp_path / "link").is_symlink()
    assert (tmp_path / "real" / "r.json").read_text() == "new"


# ------------------------------------------------------------------------------------ `run`
def test_run_rerun_replaces_the_whole_folder(world, capsys, monkeypatch):
    monkeypatch.chdir(world)
    out = world / "out" / "r"
    assert _cli(capsys, "run", "cfg.yaml", "--out", out)[0] == 0
    (out / "grasps_v0.png").write_bytes(b"of an earlier version")
    assert _cli(capsys, "run", "cfg.yaml", "--out", out)[0] == 0
    assert not (out / "grasps_v0.png").exists()  # before: the stale file stayed
    assert _siblings(out) == []
    assert stat.S_IMODE(out.stat().st_mode) == 0o777 & ~_umask()  # before: 0o700


def _umask() -> int:
    m = os.umask(0o022)
    os.umask(m)
    return m


def test_run_refuses_a_folder_with_a_result_json_folder(world, capsys, monkeypatch):
    """Before: "nothing was written" while 8 files had been moved into OUT one by one."""
    import gentlegrasp.pipeline as pipeline_mod

    ran = []
    real = pipeline_mod.Pipeline.run
    monkeypatch.setattr(
        pipeline_mod.Pipeline, "run", lambda *a, **k: ran.append(1) or real(*a, **k)
    )
    monkeypatch.chdir(world)
    out = world / "out" / "rw"
    (out / "result.json").mkdir(parents=True)
    code, _, err = _cli(capsys, "run", "cfg.yaml", "--out", out)
    assert code == 2 and err.startswith("error: --out ") and "not an earlier output" in err, err
    assert not ran and _listing(out) == {} and (out / "result.json").is_dir()
    assert _siblings(out) == []


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_run_signal_while_writing_leaves_no_temporary_folder(world, capsys, monkeypatch, signum):
    import gentlegrasp.pipeline as pipeline_mod

    real = pipeline_mod.write_frame

    def killed_meanwhile(*a, **k):
        real(*a, **k)
        os.kill(os.getpid(), signum)
        signal.sigtimedwait([], 0)

    monkeypatch.chdir(world)
    out = world / "out" / "r"
    assert _cli(capsys, "run", "cfg.yaml", "--out", out)[0] == 0
    before = _listing(out)
    monkeypatch.setattr(pipeline_mod, "write_frame", killed_meanwhile)
    code, _, err = _cli(capsys, "run", "cfg.yaml", "--out", out)
    # one line (before, Ctrl-C: click's empty line, then "aborted")
    assert (code, err) == (128 + signum, f"{'terminated' if signum == 15 else 'interrupted'}\n")
    assert _listing(out) == before  # the earlier output, whole
    assert _siblings(out) == []  # before: .r.xxxx.tmp left (SIGTERM)


# ----------------------------------------------------------------------------------- `demo`
def _demo_cfg(world):
    cfg = world / "demo.yaml"
    cfg.write_text(GOOD + "compare: {}\n")
    return cfg


def test_demo_disk_full_is_one_line_and_writes_nothing(world, capsys, monkeypatch):
    import gentlegrasp.pipeline as pipeline_mod

    def full(*a, **k):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(pipeline_mod, "write_frame", full)
    out = world / "out" / "dm"
    code, _, err = _cli(capsys, "demo", "--config", _demo_cfg(world), "--item", "snack_box", "--out", out)  # fmt: skip
    assert code == 2 and "Traceback" not in err, err  # before: OSError traceback, exit 1
    assert err.startswith("error: --out ") and "No space left on device" in err
    assert "nothing was written" in err and not out.exists() and _siblings(out) == []


def test_demo_interrupted_rerun_keeps_the_earlier_output_whole(world, capsys, monkeypatch):
    """Before: Ctrl-C during a rerun with another seed left scene folders of the new run next
    to demo.json and the figure of the old one; a rerun with fewer items left stale scenes."""
    import gentlegrasp.demo as demo_mod

    cfg = _demo_cfg(world)
    out = world / "out" / "dm"
    items = ["--item", "snack_box", "--item", "gift_box"]
    assert _cli(capsys, "demo", "--config", cfg, *items, "--out", out)[0] == 0
    before = _listing(out)
    assert sorted(p.name for p in (out / "scenes").iterdir()) == ["gift_box-p0", "snack_box-p0"]
    real, calls = demo_mod._one_scene, []

    def second_interrupted(*a, **k):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(*a, **k)

    monkeypatch.setattr(demo_mod, "_one_scene", second_interrupted)
    code, _, err = _cli(capsys, "demo", "--config", cfg, *items, "--seed", "7", "--out", out)
    assert code == 130 and _listing(out) == before and _siblings(out) == []
    monkeypatch.setattr(demo_mod, "_one_scene", real)
    assert _cli(capsys, "demo", "--config", cfg, "--item", "snack_box", "--out", out)[0] == 0
    assert sorted(p.name for p in (out / "scenes").iterdir()) == ["snack_box-p0"]
    doc = json.loads((out / "demo.json").read_text())
    assert [r["scene_folder"] for r in doc["items"]] == ["scenes/snack_box-p0"]


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["--item", "snack_box", "--item", "snack_box"], "--item: snack_box given more than once"),
        (["--seed", "-1"], "--seed: Input should be greater than or equal to 0"),
        (["--backend", "x"], "--backend: unknown backend 'x'"),
        (["--backend", "none", "--no-execute"], "--backend none: the demo simulates its scenes"),
        (["--checkpoint", ""], "--checkpoint: empty path"),
    ],
    ids=["item-twice", "seed", "backend", "backend-none", "checkpoint-empty"],
)
def test_demo_option_errors_name_the_option(world, capsys, monkeypatch, argv, needle):
    """Before: two rows on one scene folder, `demo defaults: scene.seed` / `backend.type`, the
    sr305 sensor's complaint, and a whole run on the shipped checkpoint for `--checkpoint ""`."""
    import gentlegrasp.demo as demo_mod

    built = []
    monkeypatch.setattr(demo_mod.Pipeline, "from_config", lambda *a, **k: built.append(1))
    if "--item" not in argv:
        argv = [*argv, "--item", "snack_box"]
    code, _, err = _cli(capsys, "demo", "--config", _demo_cfg(world), *argv, "--out", world / "d")
    lines = err.splitlines()
    assert code == 2 and len(lines) == 1 and lines[0].startswith(f"error: {needle}"), err
    assert not built and not (world / "d").exists()


# ------------------------------------------------------------------------------ `items add`
def test_items_add_folder_follows_the_umask_and_force_replaces_it_whole(tmp_path):
    from gentlegrasp.world.mesh_import import add_mesh_item

    mesh = EXAMPLES / "l_block.obj"
    kw = dict(name="blk", hardness={"default": 30}, out_dir=tmp_path, units="cm", mass=0.03)
    old = os.umask(0o022)
    try:
        dest = add_mesh_item(mesh, decomposition="hull", **kw)
    finally:
        os.umask(old)
    assert stat.S_IMODE(dest.stat().st_mode) == 0o755  # before: 0o700 (mkdtemp + rename)
    (dest / "collision_9.obj").write_text("stale")
    add_mesh_item(mesh, decomposition="hull", force=True, **kw)
    assert not (dest / "collision_9.obj").exists() and (dest / "item.yaml").is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["blk"]


def test_output_folder_on_a_mount_point_exchanges_the_entries(tmp_path, monkeypatch):
    """A container's volume cannot be renamed away: the new output is built inside it."""
    import gentlegrasp.io as io_mod

    out = tmp_path / "volume"
    out.mkdir()
    (out / "r.json").write_text("old")
    (out / "stale.png").write_text("x")
    real = os.path.ismount
    monkeypatch.setattr(io_mod.os.path, "ismount", lambda p: Path(p) == out or real(p))
    with pytest.raises(KeyboardInterrupt), output_folder(out, markers=("r.json",)) as tmp:
        assert tmp.parent == out
        (tmp / "r.json").write_text("new")
        raise KeyboardInterrupt
    assert _listing(out) == {"r.json": b"old", "stale.png": b"x"}
    with output_folder(out, markers=("r.json",)) as tmp:
        (tmp / "r.json").write_text("new")
    assert _listing(out) == {"r.json": b"new"} and sorted(os.listdir(out)) == ["r.json"]
    assert sorted(os.listdir(tmp_path)) == ["volume"]
