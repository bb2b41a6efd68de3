"""`gentlegrasp.io.out_lock`, the lock of the commands that write into --out in place (`train`,
`evaluate grasps`, `evaluate stiffness`), where the lock file cannot be made or a folder on
the way is a broken symbolic link (review11 items 1 and 2)."""

from __future__ import annotations

import errno
import os
import shutil
import subprocess
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from gentlegrasp.errors import UserError
from gentlegrasp.io import out_lock


@pytest.fixture
def read_only() -> Iterator[Callable[[Path], Path]]:
    """Makes a folder read-only: mode 0o555, and for root (who writes in it all the same)
    ``chattr +i`` as well; skips where neither makes it read-only. Undone after the test."""
    done: list[tuple[Path, bool]] = []

    def make(folder: Path) -> Path:
        folder.chmod(0o555)
        immutable = False
        if os.access(folder, os.W_OK):  # root: the mode is not enforced
            chattr = shutil.which("chattr")
            if chattr is None or subprocess.run([chattr, "+i", str(folder)]).returncode != 0:
                folder.chmod(0o755)
                pytest.skip("cannot make a read-only folder here (root without chattr +i)")
            immutable = True
        done.append((folder, immutable))
        assert not os.access(folder, os.W_OK)
        return folder

    yield make
    for folder, immutable in reversed(done):
        if immutable:
            subprocess.run(["chattr", "-i", str(folder)], check=True)
        folder.chmod(0o755)


def _busy(out: Path, held: Path) -> str:
    return (
        f"--out {out}: another gentlegrasp command is writing {out} (it holds {held}); wait for "
        "it to finish or choose another folder"
    )


def test_an_out_in_a_read_only_parent_is_still_locked(
    tmp_path: Path, read_only: Callable[[Path], Path], capsys: pytest.CaptureFixture[str]
) -> None:
    """Was: the lock file `.own.lock` could not be made in the read-only parent and no lock was
    taken, silently: two `train --resume` on a pre-made folder both trained into it. Now the
    existing folder itself is locked (as a mount point is): a second command is refused."""
    out = tmp_path / "imm" / "own"
    out.mkdir(parents=True)
    read_only(out.parent)
    with out_lock(out) as held:
        assert held
        with pytest.raises(UserError) as e, out_lock(out):
            pass
        assert str(e.value) == _busy(out, out)
    assert capsys.readouterr().err == ""  # a lock was held: no warning
    with out_lock(out) as held:  # released
        assert held


def test_a_command_that_cannot_open_the_lock_file_is_refused_by_one_that_could(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The first command made `.own.lock` (the parent writable to its user); one that cannot
    open it (another user: EACCES, as simulated here) locks the folder, which the first holds
    as well: refused."""
    out = tmp_path / "p" / "own"
    out.mkdir(parents=True)
    lock, real_open = out.parent / ".own.lock", os.open

    def denied(path: object, *a: object, **k: object) -> int:
        if str(path) == str(lock):
            raise PermissionError(errno.EACCES, os.strerror(errno.EACCES), str(path))
        return real_open(path, *a, **k)

    with out_lock(out) as held:
        assert held and lock.exists()
        monkeypatch.setattr(os, "open", denied)
        with pytest.raises(UserError) as e, out_lock(out):
            pass
        assert str(e.value) == _busy(out, out)
        monkeypatch.undo()
    assert not lock.exists()


def test_no_lock_possible_is_said_in_one_warning_line(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """A filesystem without `flock` (ENOLCK): the command goes on, as before it took a lock,
    and one warning line says that a second command would not be refused. Where OUT cannot be
    made either (missing, in a read-only parent), nothing is said here: the command's own check
    gives its one line."""
    import fcntl

    def no_flock(fd: int, op: int) -> None:
        raise OSError(errno.ENOLCK, os.strerror(errno.ENOLCK))

    out = tmp_path / "o"
    out.mkdir()
    monkeypatch.setattr(fcntl, "flock", no_flock)
    with out_lock(out) as held:
        assert not held
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 1, lines
    assert lines[0].startswith(f"warning: --out {out}: cannot be locked (")
    assert str(tmp_path / ".o.lock") in lines[0] and os.strerror(errno.ENOLCK) in lines[0]
    assert lines[0].endswith(f"a second command writing {out} at the same time is not refused")
    assert not (tmp_path / ".o.lock").exists()


def test_no_warning_where_out_cannot_be_made(
    tmp_path: Path, read_only: Callable[[Path], Path], capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "ro").mkdir()
    parent = read_only(tmp_path / "ro")
    with out_lock(parent / "new") as held:
        assert not held
    assert capsys.readouterr().err == ""
    (tmp_path / "f").write_text("x")  # a parent that is a file (`generate` locks before its
    with out_lock(tmp_path / "f" / "new") as held:  # check; it said "cannot be locked" too)
        assert not held
    assert capsys.readouterr().err == ""


@pytest.mark.parametrize("spelling", ["runs/exp1", "runs/a/b", "runs"])
def test_a_broken_link_on_the_way_is_refused_and_nothing_made_at_its_target(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, spelling: str
) -> None:
    """Was: `runs -> mnt/disk/runs` (the disk not mounted): the lock's `mkdir -p` of the
    resolved parent made mnt/disk/runs, after which the command's check found no broken link
    and `train` / `evaluate grasps` wrote their run at the link's target (on the root disk).
    Now the line the checks gave before, and nothing is made."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "mnt" / "disk").mkdir(parents=True)
    Path("runs").symlink_to(tmp_path / "mnt" / "disk" / "runs")
    with pytest.raises(UserError) as e, out_lock(spelling):
        pass
    assert str(e.value) == (
        f"--out {spelling}: runs is a broken symbolic link (or a link loop); expected a folder "
        "(new or existing)"
    )
    assert list((tmp_path / "mnt" / "disk").iterdir()) == []
    assert not list(tmp_path.glob(".*.lock")) and not list(tmp_path.glob("mnt/**/.*.lock"))


@pytest.mark.parametrize("length", [249, 250, 255])
def test_a_new_out_with_a_long_name_is_locked_too(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], length: int
) -> None:
    """Was (review12 #5): a new --out named with 250-255 bytes got no lock, `.NAME.lock` being
    longer than a file name may be (ENAMETOOLONG): a second command was not refused, and the
    warning gave the full path three times (about 800 characters). Now such a name gets a
    shorter lock file (cut + hash, at most 255 bytes): a second command is refused, no warning,
    no file left; 249 bytes keeps `.NAME.lock`, the name older versions use."""
    out = tmp_path / ("é" + "n" * (length - 2))  # 2 bytes + length - 2: `length` bytes
    assert len(os.fsencode(out.name)) == length
    with out_lock(out) as held:
        assert held
        (lock,) = [p for p in tmp_path.iterdir() if p.name.endswith(".lock")]
        assert len(os.fsencode(lock.name)) <= 255
        assert (lock.name == f".{out.name}.lock") is (length == 249)
        with pytest.raises(UserError) as e, out_lock(out):
            pass
        assert str(e.value) == _busy(out, lock)
        out.mkdir()  # made meanwhile, as the command does: the same lock file
        with pytest.raises(UserError), out_lock(out):
            pass
    assert capsys.readouterr().err == ""
    assert sorted(p.name for p in tmp_path.iterdir()) == [out.name]


def test_two_long_names_that_share_the_cut_do_not_share_a_lock(tmp_path: Path) -> None:
    """The shortened lock-file names differ by the hash: two commands on two such folders
    both run (no lock was taken for either before review12)."""
    a, b = tmp_path / ("n" * 254 + "a"), tmp_path / ("n" * 254 + "b")
    with out_lock(a) as held_a, out_lock(b) as held_b:
        assert held_a and held_b
        assert len([p for p in tmp_path.iterdir() if p.name.endswith(".lock")]) == 2


def test_the_no_lock_warning_clips_long_paths(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """Was (review12 #5): the warning printed the whole path three times (~800 characters for
    a 250-byte name); each path is now cut (`validation.clip`, 160 characters)."""
    import fcntl

    def no_flock(fd: int, op: int) -> None:
        raise OSError(errno.ENOLCK, os.strerror(errno.ENOLCK))

    out = tmp_path / ("n" * 250)
    out.mkdir()
    monkeypatch.setattr(fcntl, "flock", no_flock)
    with out_lock(out) as held:
        assert not held
    (line,) = capsys.readouterr().err.splitlines()
    assert line.startswith("warning: --out ") and "cannot be locked" in line
    assert "n" * 200 not in line, line  # every path cut
    assert line.count("...") == 4, line  # OUT twice, the lock file and OUT in the reasons


@pytest.mark.parametrize("code", [errno.EACCES, errno.EPERM])
def test_someone_elses_lock_file_in_the_way_is_warned_about(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], code: int
) -> None:
    """Review 39 D1: `.out.lock` is there and belongs to another user (EACCES on the O_CREAT
    open, as simulated here; or a sticky /tmp with fs.protected_regular); OUT is new and its
    parent writable, so OUT gets made and the command runs without a lock. Was: no warning
    (any EACCES was read as "OUT cannot be made either"). Now the one warning line."""
    out, lock, real_open = tmp_path / "out", tmp_path / ".out.lock", os.open
    lock.write_text("")

    def denied(path: object, *a: object, **k: object) -> int:
        if str(path) == str(lock):
            raise PermissionError(code, os.strerror(code), str(path))
        return real_open(path, *a, **k)

    monkeypatch.setattr(os, "open", denied)
    with out_lock(out) as held:
        assert not held
    monkeypatch.undo()
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 1, lines
    assert lines[0] == (
        f"warning: --out {out}: cannot be locked ({lock}: {os.strerror(code)}); a second "
        f"command writing {out} at the same time is not refused"
    )
    assert lock.exists()  # someone else's: left alone


def test_no_lock_file_and_permission_denied_is_still_cannot_be_made(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """The other side of D1: EACCES where no lock file is there (the parent not writable to
    this user, as simulated here) still means OUT cannot be made: no warning (review 37 D6)."""
    out, lock, real_open = tmp_path / "out", tmp_path / ".out.lock", os.open

    def denied(path: object, *a: object, **k: object) -> int:
        if str(path) == str(lock):
            raise PermissionError(errno.EACCES, os.strerror(errno.EACCES), str(path))
        return real_open(path, *a, **k)

    monkeypatch.setattr(os, "open", denied)
    with out_lock(out) as held:
        assert not held
    monkeypatch.undo()
    assert capsys.readouterr().err == ""
