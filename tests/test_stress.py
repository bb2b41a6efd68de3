"""A small seeded stress run per backend (benchmarks/stress.py): random scenes through reset,
capture and one FGE grasp; no explosion, NaN or impossible outcome, and resumable."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

from gentlegrasp.types import OUTCOME_REASONS

ROOT = Path(__file__).resolve().parents[1]


def _hashes() -> dict[str, str]:
    """The content hash of every item a stress scene may draw (both splits), by name."""
    from gentlegrasp.world import get_item, item_names

    return {n: get_item(n).content_hash() for n in item_names() if get_item(n).split}


def _stress():
    spec = importlib.util.spec_from_file_location("gg_stress", ROOT / "benchmarks" / "stress.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.parametrize("backend", ["pybullet", "mujoco"])
def test_small_stress_run_is_clean(backend, tmp_path, capsys):
    stress = _stress()
    out = tmp_path / backend
    argv = ["--backend", backend, "--attempts", "2", "--seed", "7", "--out", str(out)]
    argv += ["--cache-dir", str(tmp_path / "cache")]
    assert stress.main(argv) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["attempts"] == 2
    assert json.loads((out / "run.json").read_text()) == {  # the header (review 42 D3)
        "format": "gentlegrasp.stress/1",
        "backend": backend,
        "seed": 7,
        "force_n": 62.5,
        "world_revision": 2,
        "item_hashes": _hashes(),  # review 43 D2
    }
    bad = {k: v for k, v in s["categories"].items() if k not in ("clean", "sim_unstable")}
    assert bad == {"explosion": 0, "nan": 0, "out_of_bounds": 0, "error": 0}
    assert s["categories"]["clean"] == 2  # these seeds: no blow-up at all
    recs = [json.loads(x) for x in (out / "attempts.jsonl").read_text().splitlines()]
    for r in recs:
        assert r["reason"] in (*OUTCOME_REASONS, "no_candidate")
        o = r.get("outcome")
        if o and o["l_c_m"] is not None:
            assert 0 <= o["l_g_m"] <= o["l_c_m"] <= 0.14
    # resumable: a second run with one more attempt only runs the new one
    assert stress.main([*argv[:3], "3", *argv[4:]]) == 0
    recs2 = [json.loads(x) for x in (out / "attempts.jsonl").read_text().splitlines()]
    assert [r["i"] for r in recs2] == [0, 1, 2] and recs2[:2] == recs
    assert stress.draw_scene(7, 2) == stress.draw_scene(7, 2)  # seeded scenes


def test_stress_classifies_impossible_outcomes():
    stress = _stress()

    class Fake:  # a hand-made outcome (GraspOutcome itself refuses these values)
        def __init__(self, l_c, l_g, reason="dropped"):
            self.l_c, self.l_g, self.reason = l_c, l_g, reason
            self.predicted_closure = self.slip_close = None

    assert stress.classify_attempt(Fake(0.05, 0.04), "") == "clean"
    assert stress.classify_attempt(Fake(0.05, -0.036), "") == "out_of_bounds"
    assert stress.classify_attempt(Fake(0.05, 0.06), "") == "out_of_bounds"
    assert stress.classify_attempt(Fake(float("nan"), 0.04), "") == "nan"
    assert stress.classify_attempt(Fake(None, None), "juice_bottle at [614, 1159, -382] m") == (
        "explosion"
    )
    assert stress.classify_attempt(Fake(None, None, "sim_unstable"), "x at [9, 9, 9] m") == (
        "sim_unstable"
    )


def test_stress_rejects_bad_options(tmp_path, capsys):
    stress = _stress()
    assert stress.main(["--backend", "gazebo", "--out", str(tmp_path)]) == 2
    assert "--backend" in capsys.readouterr().err
    assert stress.main(["--backend", "mujoco", "--attempts", "0", "--out", str(tmp_path)]) == 2
    assert stress.main(["--backend", "mujoco", "--force", "500", "--out", str(tmp_path)]) == 2
    assert not any(tmp_path.iterdir())  # nothing written


# ------------------------------------------------------------ the header (review 42 D3)
class _NoWork(Exception):
    pass


def _folder(tmp_path: Path, header: dict | None, records: int = 2) -> Path:
    out = tmp_path / "st"
    out.mkdir()
    if header is not None:
        (out / "run.json").write_text(json.dumps(header))
    rec = {"category": "clean", "reason": "ok", "seconds": 1.0}
    lines = [json.dumps({"i": i, **rec}) for i in range(records)]
    (out / "attempts.jsonl").write_text("".join(x + "\n" for x in lines))
    return out


PB0 = {
    "format": "gentlegrasp.stress/1",
    "backend": "pybullet",
    "seed": 0,
    "force_n": 62.5,
    "world_revision": 2,
}


def _refused(stress, argv, out, capsys, monkeypatch) -> str:
    def no_work(*a, **k):
        raise _NoWork

    monkeypatch.setattr(stress, "make_backend", no_work)
    before = {f.name: f.read_bytes() for f in out.iterdir()}
    capsys.readouterr()
    assert stress.main([*argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "Traceback" not in err
    assert {f.name: f.read_bytes() for f in out.iterdir()} == before  # nothing written
    return err


@pytest.mark.parametrize(
    ("header", "argv", "diff"),
    [
        (
            PB0,
            ["--backend", "mujoco", "--attempts", "3", "--seed", "5", "--force", "100"],
            '--backend: folder has "pybullet", command asks "mujoco"; --seed: folder has 0, '
            "command asks 5; --force: folder has 62.5, command asks 100.0",
        ),
        (
            {**PB0, "world_revision": 1},
            ["--backend", "pybullet", "--attempts", "3"],
            "the world revision: folder has 1, command asks 2",
        ),
        (
            {**PB0, "seed": True},  # not seed 1: a true is no seed
            ["--backend", "pybullet", "--attempts", "3", "--seed", "1"],
            "--seed: folder has true, command asks 1",
        ),
    ],
    ids=["backend-seed-force", "world-revision", "bool-seed"],
)
def test_a_resume_of_another_stress_run_is_refused(
    tmp_path, capsys, monkeypatch, header, argv, diff
):
    """Review 42 D3: a folder of PyBullet attempts at seed 0 and 62.5 N was continued with
    MuJoCo at seed 5 and 100 N, rc 0, and its summary mixed the two. Now one line, exit 2,
    before any work."""
    stress = _stress()
    out = _folder(tmp_path, header)
    assert _refused(stress, argv, out, capsys, monkeypatch) == (
        f"error: --out {out}: holds a stress run made otherwise ({diff}), so a resume would mix "
        "the two in one summary; use another --out, or the folder's settings"
    )


def test_records_without_a_header_are_refused_and_none_start_anew(tmp_path, capsys, monkeypatch):
    stress = _stress()
    out = _folder(tmp_path, None)
    assert _refused(stress, ["--backend", "pybullet"], out, capsys, monkeypatch) == (
        f"error: --out {out}: holds 2 attempt record(s) but no run.json (made before stress.py "
        "recorded its backend, seed, force and world revision), so what they were made with is "
        f"unknown; use another --out, or delete {out / 'attempts.jsonl'} to start anew (a folder "
        "holding every asked-for attempt is re-summarised)"
    )
    (out / "attempts.jsonl").write_text("")  # no records: a fresh run, which writes the header
    with pytest.raises(_NoWork):
        stress.main(["--backend", "pybullet", "--out", str(out)])
    assert json.loads((out / "run.json").read_text()) == {**PB0, "item_hashes": _hashes()}
    with pytest.raises(_NoWork):  # and the same settings go on
        stress.main(["--backend", "pybullet", "--attempts", "5", "--out", str(out)])


# ------------------------------------------------- item hashes, re-summaries (review 43 D2, D3)
def test_a_resume_whose_items_changed_is_refused(tmp_path, capsys, monkeypatch):
    """Review 43 D2: the header recorded no item hashes, so an `items add --force` (or an item
    added to a split) between two sessions mixed two item sets in one summary, rc 0."""
    stress = _stress()
    now = _hashes()
    first = next(iter(now))
    changed = {**now, first: "0" * 12}
    added = {k: v for k, v in now.items() if k != first}
    out = _folder(tmp_path, {**PB0, "item_hashes": changed})
    assert _refused(
        stress, ["--backend", "pybullet", "--attempts", "3"], out, capsys, monkeypatch
    ) == (
        f"error: --out {out}: the shipped item {first} changed since its scenes were made "
        "(another gentlegrasp version?); a resume would mix two items of one name in one "
        "summary. To finish it, use the gentlegrasp that began it (shipped item "
        f"{first}), or use another --out"
    )
    (out / "run.json").write_text(json.dumps({**PB0, "item_hashes": added}))
    err = _refused(stress, ["--backend", "pybullet", "--attempts", "3"], out, capsys, monkeypatch)
    assert f"{first} now drawn from the train and unknown splits too (added?)" in err
    assert f"To finish it, remove {first}, or use another --out" in err, err
    # every asked-for attempt there: nothing runs, nothing mixes; re-summarised, header kept
    head = (out / "run.json").read_bytes()
    assert stress.main(["--backend", "pybullet", "--attempts", "2", "--out", str(out)]) == 0
    assert (out / "run.json").read_bytes() == head
    assert json.loads((out / "summary.json").read_text())["attempts"] == 2
    # the same items: the resume goes on
    (out / "run.json").write_text(json.dumps({**PB0, "item_hashes": now}))
    with pytest.raises(_NoWork):
        stress.main(["--backend", "pybullet", "--attempts", "3", "--out", str(out)])


def test_a_header_without_item_hashes_gets_them_from_here_on(tmp_path, monkeypatch):
    """A header from before review 43 (no item hashes): resumed as before, with today's hashes
    recorded after its attempts, so the next resume is checked."""
    stress = _stress()
    out = _folder(tmp_path, PB0)
    monkeypatch.setattr(stress, "make_backend", lambda *a: (_ for _ in ()).throw(_NoWork()))
    with pytest.raises(_NoWork):
        stress.main(["--backend", "pybullet", "--attempts", "3", "--out", str(out)])
    assert json.loads((out / "run.json").read_text()) == {
        **PB0,
        "item_hashes": _hashes(),
        "item_hashes_recorded_after_attempts": 2,
    }


def test_a_finished_folder_without_a_header_is_re_summarised(tmp_path, capsys, monkeypatch):
    """Review 43 D3 (a): a finished folder made before the header (39a7452) was refused, and
    both ways out redid every attempt. Now, every asked-for attempt there, it is re-summarised
    with one warning: no backend started, no header made up, no world revision claimed."""
    stress = _stress()
    out = _folder(tmp_path, None)
    monkeypatch.setattr(stress, "make_backend", lambda *a: (_ for _ in ()).throw(_NoWork()))
    capsys.readouterr()
    assert stress.main(["--backend", "pybullet", "--attempts", "2", "--out", str(out)]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert err[0] == (
        f"warning: {out}: its 2 attempt record(s) have no run.json (made before stress.py "
        "recorded its settings), so what they were made with is unchecked; every asked-for "
        "attempt is there, so they are only re-summarised"
    )
    assert not (out / "run.json").exists()
    s = json.loads((out / "summary.json").read_text())
    assert s["attempts"] == 2 and "world_revision" not in s


def test_a_header_without_records_starts_anew(tmp_path, monkeypatch):
    """Review 43 D3 (b): a run interrupted before its first attempt left a MuJoCo header and no
    record, and a PyBullet run there was refused. Nothing would mix: it starts anew."""
    stress = _stress()
    out = _folder(tmp_path, {**PB0, "backend": "mujoco"}, records=0)
    monkeypatch.setattr(stress, "make_backend", lambda *a: (_ for _ in ()).throw(_NoWork()))
    with pytest.raises(_NoWork):
        stress.main(["--backend", "pybullet", "--attempts", "1", "--out", str(out)])
    assert json.loads((out / "run.json").read_text()) == {**PB0, "item_hashes": _hashes()}
