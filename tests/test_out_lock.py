"""`gentlegrasp.io.out_lock`, the lock of the commands that write into --out in place (`train`,
`evaluate grasps`, `evaluate stiffness`), where the lock file cannot be made or a folder on
the way is a broken symbolic link (review11 items 1 and 2)."""

from __future__ import annotations

from pathlib import Path

import pytest

from gentlegrasp.errors import UserError
from gentlegrasp.io import out_lock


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
