"""`evaluate grasps` bookkeeping (review 7, defects 9 and 10): run.json records every
invocation, also one that failed or was interrupted; a second command on the same --out at the
same time is refused by the `.OUT.lock` the other commands take; a finished scene whose figure
images were deleted is noticed on resume. The test suite's fake world: about a second a run."""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from conftest import FakePlugin

from gentlegrasp import StiffnessMap, hookimpl
from gentlegrasp.cli import main
from gentlegrasp.config import StrictModel
from gentlegrasp.plugins import get_registry

#: estimate() calls left before the `boom` estimator raises (None: never), or instead calls
#: ``then()`` once and goes on
_LEFT: dict[str, Any] = {"n": None, "interrupt": 0, "then": None}


class _Boom:
    def __init__(self, cfg: StrictModel) -> None:
        pass

    def estimate(self, frame):
        if _LEFT["n"] is not None:
            if _LEFT["n"] == 0:
                if _LEFT["then"] is not None:
                    then, _LEFT["then"], _LEFT["n"] = _LEFT["then"], None, None
                    then()
                    return StiffnessMap(np.full(frame.shape, 0.5, np.float32), source="boom")
                if _LEFT["interrupt"]:
                    raise KeyboardInterrupt
                raise RuntimeError("boom at the third scene")
            _LEFT["n"] -= 1
        return StiffnessMap(np.full(frame.shape, 0.5, np.float32), source="boom")


class _BoomPlugin:
    @hookimpl
    def register_stiffness_estimators(self, register):
        register("boom", _Boom, config=StrictModel)


@pytest.fixture
def world():
    reg = get_registry()
    reg.register_plugin(FakePlugin(), name="fake-world")
    reg.register_plugin(_BoomPlugin(), name="boom-test")
    _LEFT.update(n=None, interrupt=0, then=None)
    try:
        yield reg
    finally:
        _LEFT.update(n=None, interrupt=0, then=None)
        for name in ("boom-test", "fake-world"):
            if name in reg.records:
                reg.unregister_plugin(name)


def _argv(out: Path, scenes: int = 4) -> list[str]:
    return [
        "evaluate", "grasps", "--backend", "fake", "--scenes", str(scenes), "--size", "64",
        "--scorer", "highest", "--estimator", "boom", "--no-progress", "--out", str(out),
    ]  # fmt: skip


def _main(argv: list[str], capsys) -> tuple[int, str]:
    capsys.readouterr()
    try:
        main(argv)
        code = 0
    except SystemExit as e:
        code = e.code if isinstance(e.code, int) else 1
    captured = capsys.readouterr()
    return code, captured.out + captured.err


def _runs(out: Path) -> list[dict]:
    return json.loads((out / "run.json").read_text())["runs"]


@pytest.mark.parametrize("how", ["failed", "interrupted"])
def test_a_failed_or_interrupted_invocation_is_in_run_json(world, tmp_path, capsys, how):
    """Was: run.json, documented to record every invocation, listed only the resume (`rr`: the
    first run did 2 scenes and failed, rc 1; run.json showed one run, scenes_done_before 2)."""
    out = tmp_path / "e"
    _LEFT.update(n=2, interrupt=int(how == "interrupted"))  # scenes 0 and 1, then it raises
    code, text = _main(_argv(out), capsys)
    assert code == {"failed": 1, "interrupted": 130}[how], text
    (first,) = _runs(out)
    assert first["ended"] == how and first["scenes_run"] == 2 and first["attempts_run"] == 2
    assert first["scenes_done_before"] == 0 and first["wall_s"] >= 0
    if how == "failed":
        assert "boom at the third scene" in first["error"]
    else:
        assert "error" not in first
    _LEFT.update(n=None)
    code, text = _main(_argv(out), capsys)  # the resume finishes and is recorded after it
    assert code == 0, text
    runs = _runs(out)
    assert runs[0] == first and len(runs) == 2
    assert runs[1]["ended"] == "completed" and runs[1]["scenes_done_before"] == 2
    assert runs[1]["scenes_run"] == 2


def test_a_new_run_that_fails_before_its_first_scene_still_leaves_no_trace(world, tmp_path, capsys):
    out = tmp_path / "a" / "e"
    _LEFT.update(n=0)
    code, text = _main(_argv(out), capsys)
    assert code == 1, text
    assert not (tmp_path / "a").exists()  # nor the parent made for the lock file


def test_a_second_command_on_the_same_out_is_refused(world, tmp_path, capsys):
    """Was: two `evaluate grasps` on the same --out at once both evaluated every scene and
    exited 0 (run.json: two runs with scenes_done_before 0). Now the second is refused with the
    line the other commands give, and the folder is left as it was."""
    from gentlegrasp.io import out_lock

    out = tmp_path / "e"
    assert _main(_argv(out, scenes=1), capsys)[0] == 0
    before = {p: p.read_bytes() for p in sorted(out.rglob("*")) if p.is_file()}
    with out_lock(out) as held:  # as a running `evaluate grasps` (or any command) holds it
        assert held
        code, text = _main(_argv(out, scenes=1), capsys)
    assert code == 2
    lock = tmp_path / ".e.lock"
    assert text.strip() == (
        f"error: --out {out}: another gentlegrasp command is writing {out} (it holds {lock}); "
        "wait for it to finish or choose another folder"
    )
    assert {p: p.read_bytes() for p in sorted(out.rglob("*")) if p.is_file()} == before
    assert not lock.exists()  # removed by its holder
    assert _main(_argv(out, scenes=1), capsys)[0] == 0  # once it is free, the resume runs
    assert not lock.exists()  # and removed after this command too


def test_a_deleted_figure_scene_npz_is_named_on_resume_and_the_advice_works(
    world, tmp_path, capsys
):
    """Was: after `rm OUT/scenes/000003.npz` a resume exited 0 with a figure6 of one scene
    fewer (281 KB instead of 387 KB), while a 0-byte .npz was an error. Now the missing file is
    one line naming it, exit 2, nothing changed; deleting the scene's .json as it says
    evaluates the scene anew, and the summary is the uninterrupted one."""
    out = tmp_path / "e"
    assert _main(_argv(out, scenes=5), capsys)[0] == 0  # scenes 0-3 have images, 4 has none
    scenes = out / "scenes"
    assert sorted(p.name for p in scenes.glob("*.npz")) == [f"{i:06d}.npz" for i in range(4)]
    summary = json.loads((out / "summary.json").read_text())
    assert _main(_argv(out, scenes=5), capsys)[0] == 0  # a complete folder resumes as it was
    (scenes / "000003.npz").unlink()
    before = {p: p.read_bytes() for p in sorted(out.rglob("*")) if p.is_file()}
    code, text = _main(_argv(out, scenes=5), capsys)
    assert code == 2
    assert text.strip() == (
        f"error: {scenes / '000003.npz'}: missing (the Figure-6 images of scene 3, written with "
        f"000003.json); delete {scenes / '000003.json'}, then run the same command again to "
        "evaluate scene 3 anew"
    )
    assert {p: p.read_bytes() for p in sorted(out.rglob("*")) if p.is_file()} == before
    (scenes / "000003.json").unlink()
    code, text = _main(_argv(out, scenes=5), capsys)
    assert code == 0 and "resuming, 4/5 scenes already done" in text, text
    assert (scenes / "000003.npz").is_file()
    assert json.loads((out / "summary.json").read_text()) == summary


@pytest.mark.parametrize("how", ["moved", "deleted", "replaced"])
def test_an_out_moved_or_deleted_while_it_runs_stops_the_run(world, tmp_path, capsys, how):
    """Was: `--out` moved away (or deleted) during scene 2 of 4: the run made the folder anew
    at the old path with scenes/000002.json and the next ones, failed at the summary (scenes 0-1
    missing there) and wrote run.json: a folder with no manifest, silently partial. Now the
    next write finds that `--out` is no longer the folder the run started in: one line, exit 1
    (not the arguments' fault), nothing more written in either place; the moved folder resumes
    where it was."""
    out, moved = tmp_path / "e", tmp_path / "moved"

    def away() -> None:
        if how == "deleted":
            shutil.rmtree(out)
        else:
            out.rename(moved)
            if how == "replaced":  # a new folder of the same name: not the run's either
                out.mkdir()

    _LEFT.update(n=2, then=away)  # while scene 2 is evaluated (scenes 0 and 1 are written)
    code, text = _main(_argv(out), capsys)
    assert (code, text.strip()) == (
        1,
        f"error: --out {out}: moved or deleted while the command ran (it is no longer the "
        "folder the evaluation started writing); stopped, nothing more written: put the "
        "folder back and run the same command again to finish it",
    )
    if how == "replaced":
        assert list(out.iterdir()) == []
    else:
        assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        {"moved": ["moved"], "deleted": [], "replaced": ["e", "moved"]}[how]
    )
    if how != "deleted":
        assert sorted(p.name for p in moved.iterdir()) == ["manifest.json", "scenes"]
        assert sorted(p.name for p in (moved / "scenes").iterdir()) == [
            "000000.json", "000000.npz", "000001.json", "000001.npz"
        ]  # fmt: skip
        moved.rename(tmp_path / "back") if how == "replaced" else moved.rename(out)
        back = tmp_path / ("back" if how == "replaced" else "e")
        code, text = _main(_argv(back), capsys)
        assert code == 0 and "resuming, 2/4 scenes already done" in text, text
