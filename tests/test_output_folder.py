"""Whole output folders (`gentlegrasp.io.output_folder`, used by `run`, `demo`, `items add` and
`detect`): built next to OUT and swapped in at the end, so an error, Ctrl-C or SIGTERM leaves OUT
as it was and no hidden temporary folder; a rerun leaves no stale file of the earlier output; the
new folder's mode follows the umask; a folder that is not an earlier output, or holds anything
the command does not write, one of its inputs or the current folder, is never replaced; a signal
at the swap ends the command with the old or the new output complete, nothing left beside it."""

from __future__ import annotations

import errno
import json
import os
import re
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
    with output_folder(out, markers=("r.json",), owns=("*.png",)) as tmp:
        (tmp / "r.json").write_text("1")
        (tmp / "stale.png").write_text("x")
        assert not out.exists()  # nothing at OUT until the block ends
    assert _listing(out) == {"r.json": b"1", "stale.png": b"x"}
    with output_folder(out, markers=("r.json",), owns=("*.png",)) as tmp:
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


# the longest NAME whose temporary folders keep `.NAME.` (io._TEMP_ROOM: 241 before the mark)
_KEEPS = 255 - 2 - (len("gentlegrasp-") + 8 + 4)


@pytest.mark.parametrize("length", [_KEEPS, _KEEPS + 1, 241, 242, 250, 255])
def test_output_folder_with_a_long_name_fits_its_temporary_folders(tmp_path, length):
    """Was: OUT named with 242-255 bytes (a legal name) failed with `cannot create a folder in
    ... (File name too long)`: the temporary folder `.NAME.xxxxxxxx.tmp` is 14 bytes longer than
    NAME. Now such a name gets the shortened prefix of the lock file (cut + hash): every hidden
    entry is at most 255 bytes, the rerun swaps the old output aside and removes it, nothing is
    left; 229 bytes (241 before the `gentlegrasp-` mark) keeps `.NAME.`."""
    out = tmp_path / ("é" + "n" * (length - 2))  # 2 bytes + length - 2: `length` bytes
    assert len(os.fsencode(out.name)) == length
    for text in ("first", "second"):
        with output_folder(out, markers=("r.json",)) as tmp:
            (tmp / "r.json").write_text(text)
            hidden = [p.name for p in tmp_path.iterdir() if p.name != out.name]
            assert all(len(os.fsencode(n)) <= 255 for n in hidden)
            assert tmp.name.startswith(f".{out.name}.") is (length == _KEEPS)
            assert tmp.name.startswith(".é") and tmp.name.endswith(".tmp")
    assert _listing(out) == {"r.json": b"second"} and _siblings(out) == []


@pytest.mark.parametrize("length", [247, 248, 255])
def test_the_new_output_kept_aside_for_a_long_name_is_visible_and_survives(tmp_path, length):
    """Was: for OUT named with 248-255 bytes, `OUT.new` is longer than a file name may be, so
    the new output kept aside (OUT changed while the command worked) stayed in the hidden
    `.NAME.xxxx.tmp`, which the error named and the next run removed as a killed command's
    leftover. Now it is kept as the cut name + hash + `.new` (247 bytes: `OUT.new`), at most
    255 bytes, and a rerun leaves it."""
    out = tmp_path / ("n" * length)
    out.mkdir()
    (out / "r.json").write_text("old")
    with pytest.raises(UserError) as e, output_folder(out, markers=("r.json",)) as tmp:
        (tmp / "r.json").write_text("new")
        (out / "notes.txt").write_text("mine")  # written by the user while the command works
    (kept,) = [p for p in tmp_path.iterdir() if p != out]
    assert str(e.value).endswith(f"the new output kept in {kept}")
    assert kept.name.endswith(".new") and len(os.fsencode(kept.name)) <= 255
    assert (kept.name == f"{out.name}.new") is (length == 247)
    (out / "notes.txt").unlink()
    with output_folder(out, markers=("r.json",)) as tmp:
        (tmp / "r.json").write_text("again")
    assert _listing(kept) == {"r.json": b"new"} and _listing(out) == {"r.json": b"again"}


def test_long_names_that_share_the_cut_have_their_own_temporary_folders(tmp_path):
    """The shortened prefixes differ by the hash: a killed build of one (its `.tmp` left) is
    not taken for the other's, which both build at the same time."""
    a, b = tmp_path / ("n" * 250 + "a"), tmp_path / ("n" * 250 + "b")
    with output_folder(a) as tmp_a:
        (tmp_a / "r.json").write_text("a")
        with output_folder(b) as tmp_b:
            (tmp_b / "r.json").write_text("b")
        assert tmp_a.is_dir()
    assert (a / "r.json").read_text() == "a" and (b / "r.json").read_text() == "b"
    assert sorted(os.listdir(tmp_path)) == sorted([a.name, b.name])


def test_a_build_of_a_folder_named_out_dot_something_is_not_outs_leftover(tmp_path):
    """Was: `--out o` took the hidden `.o.v2.xxxxxxxx.tmp` of a `--out o.v2` running next to it
    for a killed command's leftover (it starts with `.o.` and ends with `.tmp`) and removed
    it, and `o.v2` then failed at its swap (`could not put the new output in place (No such
    file or directory)`). Now NAME's leftovers are `.NAME.` + a dot-free random part + `.tmp`
    / `.old` only."""
    with output_folder(tmp_path / "o.v2", markers=("r.json",)) as tmp_v2:
        (tmp_v2 / "r.json").write_text("v2")
        with output_folder(tmp_path / "o", markers=("r.json",)) as tmp:
            (tmp / "r.json").write_text("o")
        assert tmp_v2.is_dir()
    assert (tmp_path / "o.v2" / "r.json").read_text() == "v2"
    assert sorted(os.listdir(tmp_path)) == ["o", "o.v2"]


def test_a_users_hidden_look_alike_is_no_leftover(tmp_path, monkeypatch, capsys):
    """Was (review15 D3): any `.o.WORD.tmp` / `.o.WORD.old` was taken for a killed command's
    leftover: a user's `.o.scratch.tmp` was removed by the next `--out o` without a word and
    `.o.mynotes.old` got the 'earlier output left by an interrupted command' warning (inside a
    mount point both were removed). Now only mkdtemp's exact random part (8 of [a-z0-9_]) is
    ours: a plain OUT's look-alikes are left alone, a mount point's are foreign (refused)."""
    from gentlegrasp.io import _leftovers, _temp_folder

    made = [_temp_folder("o", sfx, tmp_path) for sfx in (".tmp", ".old") for _ in range(50)]
    assert _leftovers(tmp_path / "o", tmp_path) == sorted(made)  # what the code creates
    for p in made:
        p.rmdir()
    with output_folder(tmp_path / "o", markers=("r.json",)) as tmp:
        (tmp / "r.json").write_text("1")
    users = [".o.scratch.tmp", ".o.mynotes.old", ".o.ABCDEFGH.tmp", ".o.abcdefghi.old"]
    # review 16 D5: 8-character words and dates were mkdtemp look-alikes; now the code's names
    # carry its mark (io._TEMP_MARK)
    users += [".o.original.tmp", ".o.backup_1.tmp", ".o.20251224.tmp", ".o.20251224.old"]
    for name in users:
        (tmp_path / name).mkdir()
        (tmp_path / name / "precious.txt").write_text("user data")
    with output_folder(tmp_path / "o", markers=("r.json",)) as tmp:
        (tmp / "r.json").write_text("2")
    assert sorted(os.listdir(tmp_path)) == sorted([*users, "o"])
    assert "interrupted command" not in capsys.readouterr().err
    (tmp_path / "m").mkdir()
    out = _old_output(tmp_path / "m")
    _fake_mount(monkeypatch, out)
    (out / ".o.scratch.tmp").mkdir()
    with (
        pytest.raises(UserError, match=r"holds \.o\.scratch\.tmp/, not written by this command"),
        output_folder(out, markers=("r.json",), owns=("*.png",)),
    ):
        pytest.fail("must not start")


# ------------------------------------------------------------------------------------ `run`
def test_run_rerun_replaces_the_whole_folder(world, capsys, monkeypatch):
    monkeypatch.chdir(world)
    out = world / "out" / "r"
    assert _cli(capsys, "run", "cfg.yaml", "--out", out)[0] == 0
    # what an earlier run of a recorded sequence wrote (a name `run` writes, so replaceable)
    (out / "frame_001").mkdir()
    (out / "frame_001" / "result.json").write_text("{}")
    assert _cli(capsys, "run", "cfg.yaml", "--out", out)[0] == 0
    assert not (out / "frame_001").exists()  # before: the stale folder stayed
    assert _siblings(out) == []
    assert stat.S_IMODE(out.stat().st_mode) == 0o777 & ~_umask()  # before: 0o700


def test_run_writes_an_out_with_a_255_byte_name(world, capsys, monkeypatch):
    """Was: `error: --out ...: cannot create a folder in ... (File name too long); choose a
    writable folder`, exit 2, for a legal 242-255 byte name."""
    monkeypatch.chdir(world)
    out = world / "out" / ("r" * 255)
    code, _, err = _cli(capsys, "run", "cfg.yaml", "--out", out)
    assert (code, err) == (0, "")
    assert (out / "result.json").is_file() and _siblings(out) == []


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

    out = tmp_path / "volume"
    out.mkdir()
    (out / "r.json").write_text("old")
    (out / "stale.png").write_text("x")
    _fake_mount(monkeypatch, out)
    owns = ("*.png",)
    with (
        pytest.raises(KeyboardInterrupt),
        output_folder(out, markers=("r.json",), owns=owns) as tmp,
    ):
        assert tmp.parent == out
        (tmp / "r.json").write_text("new")
        raise KeyboardInterrupt
    assert _listing(out) == {"r.json": b"old", "stale.png": b"x"}
    with output_folder(out, markers=("r.json",), owns=owns) as tmp:
        (tmp / "r.json").write_text("new")
    assert _listing(out) == {"r.json": b"new"} and sorted(os.listdir(out)) == ["r.json"]
    assert sorted(os.listdir(tmp_path)) == ["volume"]


# ------------------------------------------- a rerun deletes nothing the command did not write
def test_output_folder_refuses_entries_it_does_not_own(tmp_path):
    """Before: one marker file was enough, and notes the user kept next to it (or inside one of
    the output's sub-folders) were deleted with the old folder."""
    out = tmp_path / "o"
    (out / "frame_000").mkdir(parents=True)
    (out / "r.json").write_text("old")
    (out / "frame_000" / "r.json").write_text("old")
    owns = ("*.png", "frame_[0-9][0-9][0-9]/r.json")
    with output_folder(out, markers=("r.json",), owns=owns) as tmp:  # all its own: replaced
        (tmp / "r.json").write_text("new")
    assert _listing(out) == {"r.json": b"new"}
    (out / "frame_000").mkdir()
    (out / "frame_000" / "notes.txt").write_text("mine")
    (out / "notes.txt").write_text("mine")
    (out / "data").mkdir()
    before = _listing(out)
    with (
        pytest.raises(
            UserError,
            match=r"--out .*o: holds data/, frame_000/notes.txt, notes.txt, not written by this "
            r"command; .* choose another folder or remove them",
        ),
        output_folder(out, markers=("r.json",), owns=owns),
    ):
        pytest.fail("must not start")
    assert _listing(out) == before and (out / "data").is_dir() and _siblings(out) == []


@pytest.mark.parametrize("where", ["in", "in/deeper", "link"])
def test_output_folder_refuses_an_input_inside_out(tmp_path, where):
    out = tmp_path / "o"
    (out / "in" / "deeper").mkdir(parents=True)
    (out / "r.json").write_text("old")
    (out / where.replace("link", "in") / "depth.png").write_text("input")
    (tmp_path / "link").symlink_to(out / "in")
    src = tmp_path / "link" / "depth.png" if where == "link" else out / where / "depth.png"
    with (
        pytest.raises(UserError, match=f"--out .*o: the input {src} lies inside it"),
        output_folder(out, markers=("r.json",), owns=("**",), inputs=[None, src]),
    ):
        pytest.fail("must not start")
    assert (src).read_text() == "input"


@pytest.mark.parametrize("cwd", [".", "sub"])
def test_output_folder_refuses_the_current_folder(tmp_path, monkeypatch, cwd):
    """Before: `--out .` renamed the shell's current folder away and deleted it."""
    out = tmp_path / "o"
    (out / "sub").mkdir(parents=True)
    (out / "r.json").write_text("old")
    monkeypatch.chdir(out / cwd)
    with (
        pytest.raises(UserError, match=r"--out \.: is or holds the current folder"),
        output_folder(".", markers=("r.json",), owns=("sub/**",)),
    ):
        pytest.fail("must not start")
    assert _listing(out) == {"r.json": b"old"}


def test_a_deleted_current_folder_is_one_line(tmp_path, monkeypatch, capsys):
    """Before: `FileNotFoundError` traceback (os.path.abspath) on a rerun from the shell whose
    folder `--out .` had deleted."""
    gone = tmp_path / "gone"
    gone.mkdir()
    monkeypatch.chdir(gone)
    gone.rmdir()
    with pytest.raises(UserError, match=r"--out \.: the current folder no longer exists"):
        output_folder(".", markers=("r.json",)).__enter__()
    code, _, err = _cli(capsys, "view", "x")  # Path.resolve elsewhere: the same one line
    assert code == 2 and len(err.splitlines()) == 1 and "Traceback" not in err, err


def test_run_refuses_an_out_holding_other_files_or_its_inputs(world, capsys, monkeypatch):
    import gentlegrasp.pipeline as pipeline_mod

    ran = []
    monkeypatch.setattr(pipeline_mod.Pipeline, "run", lambda *a, **k: ran.append(1))
    monkeypatch.chdir(world)
    out = world / "out" / "r"
    out.mkdir()
    (out / "result.json").write_text("{}")
    (out / "cfg.yaml").write_text(GOOD)  # the config kept in OUT
    before = _listing(out)
    code, _, err = _cli(capsys, "run", out / "cfg.yaml", "--out", out)
    assert code == 2 and f"the input {out / 'cfg.yaml'} lies inside it" in err, err
    code, _, err = _cli(capsys, "run", "cfg.yaml", "--out", out)
    assert code == 2 and "holds cfg.yaml, not written by this command" in err, err
    # a `files` sensor replaying OUT's own depth_mm.png (a name `run` writes)
    (out / "cfg.yaml").unlink()
    (out / "depth_mm.png").write_bytes(b"recorded")
    real = Path(__file__).parent / "data" / "real"
    (world / "files.yaml").write_text(
        f"sensor: {{type: files, depth: '{out}/depth_*.png', intrinsics: "
        f"'{real}/intrinsics.json'}}\nscorer: {{type: highest}}\nexecute: {{enabled: false}}\n"
    )
    before = _listing(out)
    code, _, err = _cli(capsys, "run", "files.yaml", "--out", out)
    assert code == 2 and f"the input {out / 'depth_mm.png'} lies inside it" in err, err
    assert not ran and _listing(out) == before and _siblings(out) == []
    # a literal name with glob characters in an option that is no pattern (review 19 D2: it
    # was globbed, `cam[1].json` matching `cam1.json` only, and the input was not seen)
    (out / "depth_mm.png").unlink()
    (out / "cam[1].json").write_text((real / "intrinsics.json").read_text())
    (world / "files.yaml").write_text(
        f"sensor: {{type: files, depth: '{real}/depth_000.png', intrinsics: "
        f"'{out}/cam[1].json'}}\nscorer: {{type: highest}}\nexecute: {{enabled: false}}\n"
    )
    code, _, err = _cli(capsys, "run", "files.yaml", "--out", out)
    assert code == 2 and f"the input {out / 'cam[1].json'} lies inside it" in err, err
    assert not ran


# ------------------------------------------------------- signals at the swap (review item 2)
@pytest.fixture
def other_thread():
    """A second thread, as every command has (OpenBLAS, ...): a signal that the main thread
    blocks with ``pthread_sigmask`` goes to it, and Python still raises in the main thread."""
    import threading

    stop = threading.Event()
    t = threading.Thread(target=stop.wait, daemon=True)
    t.start()
    yield t
    stop.set()
    t.join()


def _signal_now(signum: int) -> None:
    os.kill(os.getpid(), signum)
    for _ in range(10_000):  # some bytecodes, where Python runs a pending handler
        pass


def _ended_by(exc: BaseException) -> int:
    return 128 + signal.SIGINT if isinstance(exc, KeyboardInterrupt) else exc.exit_code


END_SIGNALS = [signal.SIGINT, signal.SIGTERM, signal.SIGHUP]


def _fake_mount(monkeypatch, out: Path) -> None:
    """``out`` taken for a mount point (``os.path.ismount``), every other path as it is."""
    import gentlegrasp.io as io_mod

    real = os.path.ismount
    monkeypatch.setattr(io_mod.os.path, "ismount", lambda p: Path(p) == out or real(p))


def _fail_the_swap(monkeypatch, out: Path, mounted: bool, exc: BaseException):
    """``out`` a (fake) mount point or not; the swap's rename that moves the new output in
    (the 2nd rename, the 3rd on a mount point) raises ``exc``. Returns the real ``os.rename``."""
    import gentlegrasp.io as io_mod

    if mounted:
        _fake_mount(monkeypatch, out)
    real, calls = os.rename, []

    def rename(a, b, *k, **kw):
        calls.append(1)
        if len(calls) == (3 if mounted else 2):
            raise exc
        real(a, b, *k, **kw)

    monkeypatch.setattr(io_mod.os, "rename", rename)
    return real


def _old_output(tmp_path: Path) -> Path:
    out = tmp_path / "o"
    out.mkdir()
    (out / "r.json").write_text("old")
    (out / "a.png").write_text("old")
    return out


@pytest.mark.parametrize("signum", END_SIGNALS, ids=["INT", "TERM", "HUP"])
@pytest.mark.parametrize("mounted", [False, True], ids=["folder", "mount-point"])
def test_a_signal_after_the_first_rename_ends_with_the_new_output(
    tmp_path, monkeypatch, other_thread, signum, mounted
):
    """Before: KeyboardInterrupt between the two renames: no OUT at all (the new folder deleted,
    the old one only as a hidden .o.xxxx.old); on a mount point OUT half old, half new."""
    import gentlegrasp.io as io_mod

    out = _old_output(tmp_path)
    if mounted:
        _fake_mount(monkeypatch, out)
    real, sent = os.rename, []

    def rename(a, b, *k, **kw):
        real(a, b, *k, **kw)
        if not sent:
            sent.append((a, b))
            _signal_now(signum)

    monkeypatch.setattr(io_mod.os, "rename", rename)
    before = signal.getsignal(signum)
    with (
        pytest.raises((KeyboardInterrupt, Terminated)) as e,
        output_folder(out, markers=("r.json",), owns=("*.png",)) as tmp,
    ):
        (tmp / "r.json").write_text("new")
        (tmp / "b.png").write_text("new")
    assert sent and _ended_by(e.value) == 128 + signum
    assert _listing(out) == {"b.png": b"new", "r.json": b"new"}
    assert sorted(os.listdir(out)) == ["b.png", "r.json"]  # no hidden folder left inside
    assert sorted(os.listdir(tmp_path)) == ["o"]
    assert signal.getsignal(signum) == before


@pytest.mark.parametrize("signum", END_SIGNALS, ids=["INT", "TERM", "HUP"])
@pytest.mark.parametrize("mounted", [False, True], ids=["folder", "mount-point"])
def test_a_signal_before_the_first_rename_keeps_the_old_output(
    tmp_path, monkeypatch, other_thread, signum, mounted
):
    """The signal comes while the swap's hidden folder is made: the swap is cancelled, OUT
    keeps the old output, nothing is left. Before: an empty .o.xxxx.old left beside OUT."""
    import gentlegrasp.io as io_mod

    out = _old_output(tmp_path)
    if mounted:
        _fake_mount(monkeypatch, out)
    real = io_mod.tempfile.mkdtemp

    def mkdtemp(*a, **k):
        made = real(*a, **k)
        if k.get("suffix") == ".old":
            _signal_now(signum)
        return made

    monkeypatch.setattr(io_mod.tempfile, "mkdtemp", mkdtemp)
    with (
        pytest.raises((KeyboardInterrupt, Terminated)) as e,
        output_folder(out, markers=("r.json",), owns=("*.png",)) as tmp,
    ):
        (tmp / "r.json").write_text("new")
    assert _ended_by(e.value) == 128 + signum
    assert _listing(out) == {"a.png": b"old", "r.json": b"old"}
    assert sorted(os.listdir(out)) == ["a.png", "r.json"]
    assert sorted(os.listdir(tmp_path)) == ["o"]


@pytest.mark.parametrize("signum", END_SIGNALS, ids=["INT", "TERM", "HUP"])
def test_a_signal_while_the_old_output_is_removed_lets_it_finish(
    tmp_path, monkeypatch, other_thread, signum
):
    """Before: Ctrl-C while a large old output was deleted: exit 130 with .o.xxxx.old left."""
    import gentlegrasp.io as io_mod

    out = _old_output(tmp_path)
    real = io_mod._remove_tree

    def remove_tree(path):
        _signal_now(signum)
        return real(path)

    monkeypatch.setattr(io_mod, "_remove_tree", remove_tree)
    with (
        pytest.raises((KeyboardInterrupt, Terminated)) as e,
        output_folder(out, markers=("r.json",), owns=("*.png",)) as tmp,
    ):
        (tmp / "r.json").write_text("new")
    assert _ended_by(e.value) == 128 + signum
    assert _listing(out) == {"r.json": b"new"} and sorted(os.listdir(tmp_path)) == ["o"]


@pytest.mark.parametrize("mounted", [False, True], ids=["folder", "mount-point"])
def test_an_error_in_the_swap_rolls_it_back(tmp_path, monkeypatch, mounted):
    """Any exception, not only an OSError, between the renames: OUT as it was. Before: a
    RuntimeError in the second rename left no OUT (on a mount point: half of it)."""
    out = _old_output(tmp_path)
    _fail_the_swap(monkeypatch, out, mounted, RuntimeError("boom"))
    with (
        pytest.raises(RuntimeError, match="boom"),
        output_folder(out, markers=("r.json",), owns=("*.png",)) as tmp,
    ):
        (tmp / "r.json").write_text("new")
        (tmp / "b.png").write_text("new")
    assert _listing(out) == {"a.png": b"old", "r.json": b"old"}
    assert sorted(os.listdir(out)) == ["a.png", "r.json"]
    assert sorted(os.listdir(tmp_path)) == ["o"]


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["INT", "TERM"])
def test_run_signalled_at_the_swap_exits_with_the_new_output(
    world, capsys, monkeypatch, other_thread, signum
):
    """The review's swapint.py on `run`: the signal right after the old OUT is renamed away.
    Before: exit 130 and no OUT (only a hidden .r.xxxx.old)."""
    import gentlegrasp.io as io_mod

    monkeypatch.chdir(world)
    out = world / "out" / "r"
    assert _cli(capsys, "run", "cfg.yaml", "--out", out)[0] == 0
    names = sorted(_listing(out))
    (out / "frame_001").mkdir()  # of an earlier run of a sequence: gone afterwards
    (out / "frame_001" / "result.json").write_text("{}")
    real = os.rename

    def rename(a, b, *k, **kw):
        real(a, b, *k, **kw)
        if str(b).endswith(".old"):
            _signal_now(signum)

    monkeypatch.setattr(io_mod.os, "rename", rename)
    code, _, err = _cli(capsys, "run", "cfg.yaml", "--out", out)
    ended = "terminated" if signum == 15 else "interrupted"
    assert (code, err) == (128 + signum, f"--out {out}: finishing the output folder...\n{ended}\n")
    assert sorted(_listing(out)) == names and _siblings(out) == []


def test_items_add_force_replaces_only_its_own_files(tmp_path):
    """`items add --force` replaces DEST whole: the mesh the old item.yaml names goes (also
    under another name than this time's), a file the user put there stops it, and so does a
    mesh read from inside DEST."""
    import shutil

    from gentlegrasp.world.mesh_import import add_mesh_item

    kw = dict(name="blk", hardness={"default": 30}, out_dir=tmp_path / "cat", units="cm")
    kw.update(mass=0.03, decomposition="hull")
    other = tmp_path / "block_v2.obj"
    shutil.copyfile(EXAMPLES / "l_block.obj", other)
    dest = add_mesh_item(EXAMPLES / "l_block.obj", **kw)
    assert (dest / "l_block.obj").is_file()
    add_mesh_item(other, force=True, **kw)  # the old mesh l_block.obj is its own too
    assert (dest / "block_v2.obj").is_file() and not (dest / "l_block.obj").exists()
    (dest / "notes.md").write_text("where the mesh came from")
    before = _listing(dest)
    with pytest.raises(UserError, match=r"--force .*blk: holds notes.md, not written by"):
        add_mesh_item(other, force=True, **kw)
    (dest / "notes.md").unlink()
    before = _listing(dest)
    with pytest.raises(UserError, match=r"the input .*blk/block_v2.obj lies inside it"):
        add_mesh_item(dest / "block_v2.obj", force=True, **kw)
    assert _listing(dest) == before and sorted(os.listdir(tmp_path / "cat")) == ["blk"]


# ------------------------------------------------------------------ second review (f8 round)
@pytest.mark.parametrize("mounted", [False, True], ids=["folder", "mount-point"])
def test_files_added_to_out_while_the_command_works_are_kept(tmp_path, monkeypatch, mounted):
    """Before: the 'only its own entries' check ran only before the work, and a file the user
    put into OUT meanwhile was deleted with the old output. Now OUT is left as it was and the new
    output is kept aside under the name the error gives."""

    out = tmp_path / "o"
    out.mkdir()
    (out / "r.json").write_text("old")
    if mounted:
        _fake_mount(monkeypatch, out)
    with (
        pytest.raises(UserError) as e,
        output_folder(out, markers=("r.json",), owns=("*.png",)) as tmp,
    ):
        (tmp / "r.json").write_text("new")
        (out / "notes.txt").write_text("mine")  # written by the user while the command works
    msg = str(e.value)
    assert "changed while the command worked, now holds notes.txt, not written by this" in msg
    kept = (out if mounted else tmp_path) / "o.new"
    assert msg.endswith(f"left as it was and the new output kept in {kept}"), msg
    assert "\n" not in msg
    assert (out / "notes.txt").read_text() == "mine" and (out / "r.json").read_text() == "old"
    assert _listing(kept) == {"r.json": b"new"}
    hidden = [n for n in os.listdir(out.parent) + os.listdir(out) if n.startswith(".")]
    assert hidden == []


def test_run_clutter_config_twice_into_one_out(tmp_path, monkeypatch, capsys):
    """Before: every stage-option string naming an existing path was an input, so the scorer's
    ``mode: clutter`` was taken for the folder ``clutter`` that the first run wrote, and the
    second run into it failed ('the input clutter lies inside it')."""
    cfg = Path(__file__).resolve().parents[1] / "configs" / "clutter_mujoco.yaml"
    assert "mode: clutter" in cfg.read_text()
    monkeypatch.chdir(tmp_path)
    for _ in range(2):
        code, _out, err = _cli(capsys, "run", cfg, "--out", "clutter", "--no-execute")
        assert code == 0, err
        assert json.loads((tmp_path / "clutter" / "result.json").read_text())
    assert sorted(os.listdir(tmp_path)) == ["clutter"]


def test_config_inputs_takes_only_options_that_are_paths(tmp_path, monkeypatch):
    """Options that are paths by name (checkpoint, cache_dir, ...) or by the plugin's field
    (typed Path, or marked as a path like the files sensor's depth / intrinsics) are inputs; a
    choice that happens to name an existing folder is not."""
    from pydantic import BaseModel, Field

    from gentlegrasp.config import StageConfig
    from gentlegrasp.pipeline import _path_option, config_inputs

    monkeypatch.chdir(tmp_path)
    for name in ("clutter", "single", "cuda", "rec", "ck.safetensors", "cache", "in.json"):
        (tmp_path / name).mkdir()

    class Cfg:
        backend = StageConfig(type="mujoco", cache_dir="cache", mode="single")
        sensor = StageConfig(type="files", depth="rec", intrinsics="in.json")
        estimator = StageConfig(type="pix2stiffness", checkpoint="ck.safetensors", device="cuda")
        scorer = StageConfig(type="stiffness_fge", mode="clutter", extra={"weights_file": "rec"})
        scene = None

    assert sorted(config_inputs(Cfg())) == ["cache", "ck.safetensors", "in.json", "rec", "rec"]

    class Model(BaseModel):
        where: Path
        maybe: list[Path] | None = None
        marked: str = Field("", json_schema_extra={"path": True})
        mode: str = "clutter"

    f = Model.model_fields
    assert _path_option("where", f["where"]) and _path_option("maybe", f["maybe"])
    assert _path_option("marked", f["marked"]) and not _path_option("mode", f["mode"])
    assert _path_option("mesh_file") and _path_option("cache_dir") and not _path_option("model")


@pytest.mark.parametrize("name", ["frame_000 (copy)", "frame_001_best", "frame_12", "frame_00a"])
def test_run_owns_only_the_frame_folders_it_writes(tmp_path, name):
    """Before: ``frame_[0-9][0-9][0-9]*`` owned any folder starting with three digits, so a copy
    the user made of a frame (``frame_000 (copy)/``) was deleted by the next run."""
    from gentlegrasp.pipeline import RUN_MARKERS, RUN_OWNS

    out = tmp_path / "o"
    for sub in ("frame_000", "frame_1234", name):
        (out / sub).mkdir(parents=True)
        (out / sub / "result.json").write_text("{}")
    with (
        pytest.raises(UserError, match=rf"holds {re.escape(name)}/, not written by this"),
        output_folder(out, markers=RUN_MARKERS, owns=RUN_OWNS),
    ):
        pytest.fail("must not start")
    (out / name / "result.json").unlink()
    (out / name).rmdir()
    with output_folder(out, markers=RUN_MARKERS, owns=RUN_OWNS) as tmp:  # frame_NNN(N): own
        (tmp / "result.json").write_text("new")
    assert _listing(out) == {"result.json": b"new"}


@pytest.fixture
def bind_mount(tmp_path):
    """``tmp_path/o``: a bind mount (of ``tmp_path/src``, same filesystem) holding an earlier
    output; unmounted after."""
    import shutil
    import subprocess

    if os.geteuid() != 0 or shutil.which("mount") is None:
        pytest.skip("needs root and mount(8) for a real bind mount")
    src, out = tmp_path / "src", tmp_path / "o"
    src.mkdir()
    out.mkdir()
    (src / "r.json").write_text("old")
    (src / "a.png").write_text("old")
    r = subprocess.run(["mount", "--bind", str(src), str(out)], capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"mount --bind is not allowed here: {r.stderr.strip()}")
    assert not os.path.ismount(out)  # what the swap relied on before
    yield out
    subprocess.run(["umount", str(out)], check=True)


@pytest.mark.parametrize("seen", [True, False], ids=["mount-table", "after-EBUSY"])
def test_a_bind_mount_gets_the_new_output(bind_mount, monkeypatch, seen):
    """Before: os.path.ismount is False for a bind mount from the same filesystem, so after all
    the work the rename gave EBUSY and the finished output was thrown away. Now it is seen in
    the mount table, or (``seen`` False: the table does not list it) the EBUSY falls back to
    exchanging the entries."""
    import gentlegrasp.io as io_mod

    out = bind_mount
    if not seen:
        monkeypatch.setattr(io_mod, "_mount_points", set)
    with output_folder(out, markers=("r.json",), owns=("*.png",)) as tmp:
        (tmp / "r.json").write_text("new")
        (tmp / "sub").mkdir()
        (tmp / "sub" / "b.png").write_text("new")
    assert _listing(out) == {"r.json": b"new", "sub/b.png": b"new"}
    assert sorted(os.listdir(out)) == ["r.json", "sub"]
    assert sorted(os.listdir(out.parent)) == ["o", "src"]


@pytest.mark.parametrize("mounted", [False, True], ids=["folder", "mount-point"])
def test_a_failed_swap_keeps_the_new_output(tmp_path, monkeypatch, mounted):
    """Before: an OSError in the swap removed the finished new output. Now the error names the
    folder it is kept in; OUT is unchanged."""
    import gentlegrasp.io as io_mod

    out = _old_output(tmp_path)
    real = _fail_the_swap(
        monkeypatch, out, mounted, PermissionError(errno.EACCES, "Permission denied")
    )
    with (
        pytest.raises(UserError) as e,
        output_folder(out, markers=("r.json",), owns=("*.png",)) as tmp,
    ):
        (tmp / "r.json").write_text("new")
    monkeypatch.setattr(io_mod.os, "rename", real)
    kept = (out if mounted else tmp_path) / "o.new"
    assert str(e.value) == (
        f"--out {out}: could not put the new output in place (Permission denied); the old one "
        f"is unchanged, the new one kept in {kept}"
    )
    assert _listing(kept) == {"r.json": b"new"}
    assert {k: v for k, v in _listing(out).items() if not k.startswith("o.new")} == {
        "a.png": b"old",
        "r.json": b"old",
    }


def test_leftovers_of_a_killed_command_on_a_mount_point_do_not_block_a_rerun(
    tmp_path, monkeypatch, capsys
):
    """After a kill -9 at the swap on a mount point, its .o.xxxx.tmp / .o.xxxx.old stayed in OUT
    and every rerun refused OUT as 'holds .o.abcd.old/, not written by this command'. Now a
    stale .tmp is removed and an .old (the previous output) is named in a warning and replaced
    with the rest; a look-alike that is not such a folder still blocks."""

    out = _old_output(tmp_path)
    _fake_mount(monkeypatch, out)
    (out / ".o.gentlegrasp-k1ll_000.tmp").mkdir()
    (out / ".o.gentlegrasp-k1ll_000.tmp" / "r.json").write_text("half")
    (out / ".o.gentlegrasp-k2ll_000.old").mkdir()
    (out / ".o.gentlegrasp-k2ll_000.old" / "r.json").write_text("older")
    with output_folder(out, markers=("r.json",), owns=("*.png",)) as tmp:
        (tmp / "r.json").write_text("new")
    assert sorted(os.listdir(out)) == ["r.json"] and _listing(out) == {"r.json": b"new"}
    err = capsys.readouterr().err
    assert (
        ".o.gentlegrasp-k2ll_000.old holds an earlier output left by an interrupted command" in err
    )
    assert ".o.gentlegrasp-k1ll_000" not in err
    (out / ".o.gentlegrasp-k3ll_000.old").write_text("a file, not our folder")
    with (
        pytest.raises(
            UserError, match=r"holds \.o\.gentlegrasp-k3ll_000\.old, not written by this command"
        ),
        output_folder(out, markers=("r.json",), owns=("*.png",)),
    ):
        pytest.fail("must not start")


def test_a_second_signal_stops_a_slow_removal_of_the_old_output(tmp_path, monkeypatch, capsys):
    """The review's slow.py: the old output removed slowly (a slow disk), Ctrl-C pressed three
    times. Before: the repeats were dropped and the command went on removing until done. Now
    the first says 'finishing the output folder...', the second stops the removal, says where
    the old output is left, and the command ends (KeyboardInterrupt) with the new one in place."""
    out = tmp_path / "o"
    out.mkdir()
    (out / "r.json").write_text("old")
    for i in range(40):
        (out / f"f{i:02d}.png").write_text("old")
    real_unlink, n = os.unlink, []

    def slow_unlink(p, *a, **k):
        n.append(1)
        if len(n) in (3, 6, 9):  # Ctrl-C #1, #2, #3 while the old output is being removed
            os.kill(os.getpid(), signal.SIGINT)
        return real_unlink(p, *a, **k)

    with (
        pytest.raises(KeyboardInterrupt),
        output_folder(out, markers=("r.json",), owns=("*.png",)) as tmp,
    ):
        (tmp / "r.json").write_text("new")
        monkeypatch.setattr(os, "unlink", slow_unlink)
    monkeypatch.setattr(os, "unlink", real_unlink)
    assert _listing(out) == {"r.json": b"new"}
    err = capsys.readouterr().err
    assert err.count("finishing the output folder...") == 1, err
    (old,) = [p for p in tmp_path.iterdir() if p.name.endswith(".old")]
    assert (
        f"--out {out}: stopped removing the previous output (signalled again): it is left in {old}"
        in err
    ), err
    assert 6 <= len(n) < 20 and len(list(old.iterdir())) > 20  # stopped early, the rest left
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_dotdot_after_a_link_is_resolved_as_the_kernel_does(tmp_path, monkeypatch):
    """``l/../x`` with ``l`` -> ``a/b/c`` is ``a/b/x`` to the kernel; before, abspath folded the
    ``..`` first (``x`` next to ``l``), so the output went elsewhere than where `ls` shows it
    and an input written that way was not seen inside OUT."""
    (tmp_path / "a" / "b" / "c").mkdir(parents=True)
    (tmp_path / "l").symlink_to(tmp_path / "a" / "b" / "c")
    monkeypatch.chdir(tmp_path)
    with output_folder("l/../x", markers=("r.json",)) as tmp:
        (tmp / "r.json").write_text("new")
    assert _listing(tmp_path / "a" / "b" / "x") == {"r.json": b"new"}
    assert not (tmp_path / "x").exists()
    (tmp_path / "a" / "b" / "x" / "in.json").write_text("{}")
    with (
        pytest.raises(UserError, match=r"the input l/\.\./x/in\.json lies inside it"),
        output_folder(tmp_path / "a" / "b" / "x", markers=("r.json",), inputs=["l/../x/in.json"]),
    ):
        pytest.fail("must not start")


def test_items_add_force_messages_name_what_to_change(tmp_path, capsys):
    """Before: 'choose another --force' for a mesh inside DEST, and with DEST a regular file the
    refusal came after all the work as 'could not put the new output in place (Is a directory)'."""
    import shutil

    from gentlegrasp.world import mesh_import

    cat = tmp_path / "cat"
    (cat / "f").parent.mkdir()
    (cat / "f").write_text("a file")
    argv = ["items", "add", EXAMPLES / "l_block.obj", "--name", "f", "--out", cat, "--force"]
    argv += ["--units", "cm", "--mass", "0.03", "--stiffness", "30", "--decomposition", "hull"]
    code, _, err = _cli(capsys, *argv)
    assert code == 2 and f"--force {cat / 'f'}: is a file, not a folder" in err, err
    assert "choose another item folder (--out) or item name (or remove the file)" in err
    assert len(err.strip().splitlines()) == 1 and (cat / "f").read_text() == "a file"
    with pytest.raises(UserError, match=r"is a file, not a folder"):
        output_folder(cat / "f", markers=("r.json",)).__enter__()
    (cat / "f").unlink()
    kw = dict(name="blk", hardness={"default": 30}, out_dir=cat, units="cm", mass=0.03)
    dest = mesh_import.add_mesh_item(EXAMPLES / "l_block.obj", decomposition="hull", **kw)
    shutil.copyfile(EXAMPLES / "l_block.obj", dest / "mine.obj")
    with pytest.raises(UserError) as e:
        mesh_import.add_mesh_item(dest / "mine.obj", force=True, decomposition="hull", **kw)
    assert str(e.value).endswith(
        "choose another item folder (--out) or item name (or move the input out of it)"
    ), e.value


def test_a_second_command_on_the_same_out_is_refused(tmp_path):
    """Before: two commands writing one OUT at once both reported success and the last one won.
    Now the first holds a lock (.o.lock next to OUT, removed after) and the second is refused
    before it starts; OUT ends with the first one's output."""
    out = _old_output(tmp_path)
    with output_folder(out, markers=("r.json",), owns=("*.png",)) as tmp:
        (tmp / "r.json").write_text("first")
        assert (tmp_path / ".o.lock").is_file()
        with (
            pytest.raises(
                UserError,
                match=rf"--out {re.escape(str(out))}: another gentlegrasp command is writing "
                rf"{re.escape(str(out))} \(it holds {re.escape(str(tmp_path / '.o.lock'))}\)",
            ),
            output_folder(out, markers=("r.json",), owns=("*.png",)),
        ):
            pytest.fail("must not start")
    assert _listing(out) == {"r.json": b"first"} and sorted(os.listdir(tmp_path)) == ["o"]
    (tmp_path / ".o.lock").write_text("")  # left by a killed command: not locked, no obstacle
    with output_folder(out, markers=("r.json",), owns=("*.png",)) as tmp:
        (tmp / "r.json").write_text("again")
    assert _listing(out) == {"r.json": b"again"} and sorted(os.listdir(tmp_path)) == ["o"]


def test_a_killed_commands_build_next_to_a_plain_out_is_removed_by_the_rerun(tmp_path, capsys):
    """Before: a ``kill -9`` while the new output was built left ``.o.xxxx.tmp`` next to OUT,
    and no rerun removed or named it. Under the lock a rerun knows it is stale and removes it;
    an earlier output left aside (``.o.xxxx.old``) is kept and named."""
    out = _old_output(tmp_path)
    stale = tmp_path / ".o.gentlegrasp-k1ll3d00.tmp"
    stale.mkdir()
    (stale / "r.json").write_text("half")
    aside = tmp_path / ".o.gentlegrasp-k1ll3d01.old"
    aside.mkdir()
    with output_folder(out, markers=("r.json",), owns=("*.png",)) as tmp:
        (tmp / "r.json").write_text("new")
    assert _listing(out) == {"r.json": b"new"}
    assert sorted(os.listdir(tmp_path)) == [".o.gentlegrasp-k1ll3d01.old", "o"]
    assert ".o.gentlegrasp-k1ll3d01.old holds an earlier output" in capsys.readouterr().err


def test_a_second_command_on_a_mount_point_is_refused_without_a_parent_lock_file(
    tmp_path, monkeypatch
):
    """A mount point is locked on itself (its parent may be read-only, so no lock file): a
    second command is refused, and it never removes the first one's build inside OUT (before:
    with no lock it took that build for a killed command's and removed it, and the first
    command swapped in only what it wrote afterwards)."""
    out = _old_output(tmp_path)
    _fake_mount(monkeypatch, out)
    with output_folder(out, markers=("r.json",), owns=("*.png",)) as tmp:
        (tmp / "r.json").write_text("first")
        assert not (tmp_path / ".o.lock").exists()
        with (
            pytest.raises(UserError, match="another gentlegrasp command is writing"),
            output_folder(out, markers=("r.json",), owns=("*.png",)),
        ):
            pytest.fail("must not start")
        assert tmp.is_dir()
        (tmp / "b.png").write_text("first")
    assert _listing(out) == {"r.json": b"first", "b.png": b"first"}


def test_without_any_lock_another_commands_build_is_left_alone(tmp_path, monkeypatch):
    """Where no lock can be taken (``flock`` not supported), a command neither removes nor
    moves away another command's build inside a mount point."""
    import fcntl

    out = _old_output(tmp_path)
    _fake_mount(monkeypatch, out)

    def unsupported(fd, op):
        raise OSError(errno.ENOLCK, "No locks available")

    monkeypatch.setattr(fcntl, "flock", unsupported)
    with output_folder(out, markers=("r.json",), owns=("*.png",)) as first:
        (first / "r.json").write_text("first")
        with output_folder(out, markers=("r.json",), owns=("*.png",)) as second:
            (second / "r.json").write_text("second")
        assert first.is_dir() and (first / "r.json").read_text() == "first"
        assert _listing(out) == {"r.json": b"second", first.name + "/r.json": b"first"}
        (first / "b.png").write_text("first")
    assert _listing(out) == {"r.json": b"first", "b.png": b"first"}


def test_run_is_refused_before_it_builds_its_pipeline(world, capsys, monkeypatch):
    """Was (review 30 D7): `run` took OUT's lock only at the swap, after its whole pipeline: two
    runs 2.2 s apart both exited 0 (the last output won), 0.3 s apart the second was refused
    only after running everything. Now the lock comes first (held here, as a running command
    holds it): refused before the pipeline is built, OUT left as it was."""
    from gentlegrasp.io import out_lock
    from gentlegrasp.pipeline import Pipeline

    monkeypatch.chdir(world)
    out = world / "out" / "r"
    assert _cli(capsys, "run", "cfg.yaml", "--out", out)[0] == 0
    before = _listing(out)
    built = []
    real = Pipeline.from_config.__func__

    def recorded(cls, *a, **k):
        built.append(a)
        return real(cls, *a, **k)

    monkeypatch.setattr(Pipeline, "from_config", classmethod(recorded))
    with out_lock(out) as held:
        assert held
        code, _, err = _cli(capsys, "run", "cfg.yaml", "--out", out)
    assert (code, err) == (
        2,
        f"error: --out {out}: another gentlegrasp command is writing {out} (it holds "
        f"{out.parent / '.r.lock'}); wait for it to finish or choose another folder\n",
    )
    assert built == [] and _listing(out) == before and _siblings(out) == []
    assert _cli(capsys, "run", "cfg.yaml", "--out", out)[0] == 0  # free again: it runs
    assert len(built) == 1 and _siblings(out) == []


def test_a_caller_that_holds_the_lock_passes_it_on(tmp_path):
    """``output_folder(..., locked=)`` under the caller's :func:`out_lock` (what `run` and
    `detect` do from their start): no second lock (which would refuse the command itself), the
    leftovers of a killed command still cleaned up under it, and no lock file left after."""
    from gentlegrasp.io import out_lock

    out = _old_output(tmp_path)
    stale = tmp_path / ".o.gentlegrasp-k1ll3d00.tmp"
    stale.mkdir()
    kw = {"markers": ("r.json",), "owns": ("*.png",)}
    with out_lock(out) as held, output_folder(out, **kw, locked=held) as tmp:
        assert held and not stale.exists()
        (tmp / "r.json").write_text("new")
        with (
            pytest.raises(UserError, match="another gentlegrasp command is writing"),
            output_folder(out, **kw),
        ):
            pytest.fail("must not start")
    assert _listing(out) == {"r.json": b"new"} and sorted(os.listdir(tmp_path)) == ["o"]
