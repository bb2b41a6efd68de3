"""Atomic writes: the usual permissions (not mkstemp's 0600), the old file intact on error, no
temporary file left behind."""

from __future__ import annotations

import errno
import os
import stat

import pytest

from gentlegrasp import io as gio


@pytest.fixture
def umask():
    """Set the process umask for one test and restore it afterwards."""
    old = os.umask(0o022)
    os.umask(old)

    def set_(mask: int) -> None:
        os.umask(mask)

    yield set_
    os.umask(old)


def _mode(p) -> int:
    return stat.S_IMODE(os.stat(p).st_mode)


@pytest.mark.parametrize("mask, expected", [(0o022, 0o644), (0o002, 0o664), (0o077, 0o600)])
def test_new_file_gets_0666_less_umask(tmp_path, umask, mask, expected):
    umask(mask)
    gio.atomic_write_text(tmp_path / "a.json", "{}")
    # what a plain open() gives, for comparison (independent of the code under test)
    with open(tmp_path / "plain.json", "w") as f:
        f.write("{}")
    assert _mode(tmp_path / "a.json") == expected == _mode(tmp_path / "plain.json")


def test_replacing_keeps_the_old_files_mode(tmp_path, umask):
    umask(0o022)
    p = tmp_path / "a.txt"
    p.write_text("old")
    os.chmod(p, 0o640)
    gio.atomic_write_text(p, "new")
    assert p.read_text() == "new" and _mode(p) == 0o640


def test_png_gets_the_usual_mode(tmp_path, umask):
    import numpy as np

    umask(0o022)
    gio.write_png(tmp_path / "x.png", np.zeros((4, 4), np.uint8))
    assert _mode(tmp_path / "x.png") == 0o644


def test_umask_is_read_correctly(umask):
    umask(0o027)
    assert gio._umask() == 0o027
    assert os.umask(0o027) == 0o027  # reading it did not change it


def test_error_leaves_old_content_and_no_temp_file(tmp_path, monkeypatch):
    p = tmp_path / "a.txt"
    p.write_text("old")

    class Full:
        def __init__(self, f):
            self.f = f

        def __enter__(self):
            return self

        def __exit__(self, *a):
            self.f.close()

        def write(self, data):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

        def fileno(self):
            return self.f.fileno()

    real = os.fdopen
    monkeypatch.setattr(gio.os, "fdopen", lambda fd, mode: Full(real(fd, mode)))
    with pytest.raises(OSError) as e:
        gio.atomic_write_text(p, "new")
    assert e.value.errno == errno.ENOSPC
    assert p.read_text() == "old"
    assert sorted(x.name for x in tmp_path.iterdir()) == ["a.txt"]
