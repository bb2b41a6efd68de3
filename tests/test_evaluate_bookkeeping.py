"""`evaluate grasps` bookkeeping (review 7, defects 9 and 10): run.json records every
invocation, also one that failed or was interrupted; a second command on the same --out at the
same time is refused by the `.OUT.lock` the other commands take; a finished scene whose figure
images were deleted is noticed on resume. The test suite's fake world: about a second a run."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from conftest import FakePlugin

from gentlegrasp import StiffnessMap, hookimpl
from gentlegrasp.cli import main
from gentlegrasp.config import StrictModel
from gentlegrasp.plugins import get_registry

#: estimate() calls left before the `boom` estimator raises (None: never)
_LEFT: dict[str, int | None] = {"n": None, "interrupt": 0}


class _Boom:
    def __init__(self, cfg: StrictModel) -> None:
        pass

    def estimate(self, frame):
        if _LEFT["n"] is not None:
            if _LEFT["n"] == 0:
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
    _LEFT.update(n=None, interrupt=0)
    try:
        yield reg
    finally:
        _LEFT.update(n=None, interrupt=0)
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
