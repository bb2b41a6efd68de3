"""benchmarks/bench_pipeline.py runs end to end on a tiny frame and reports every stage and
sub-stage (the timers reach the estimator's and the FGE scorer's parts), the build time and the
targets; bad options fail in one line with exit status 2. Times are not checked (benchmarks
hold the speed targets)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BENCH = ROOT / "benchmarks" / "bench_pipeline.py"
CODE = ["core", *(f"plugins/{p}" for p in ("stiffness_pix2pix", "grasp_fge", "backend_pybullet"))]


def _run(*args: str) -> subprocess.CompletedProcess:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT / p) for p in CODE] + [env.get("PYTHONPATH", "")])
    return subprocess.run(
        [sys.executable, str(BENCH), *args],
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )


def test_bench_pipeline_reports_each_stage(tmp_path):
    out = tmp_path / "pipeline.json"
    proc = _run(
        "--sizes", "160x120", "--iters", "2", "--threads", "1", "--no-warmup", "--out", str(out)
    )
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(out.read_text())
    assert doc["config"].endswith("pipeline.yaml") and len(doc["load_average"]) == 2
    rows = doc["rows"]
    assert [(r["size"], r["threads"], r["warmup"]) for r in rows] == [
        ([160, 120], 1, True),
        ([160, 120], 1, False),
    ]
    parts = ("estimate.emphasis", "estimate.network", "score.prepare", "score.engine")
    for r in rows:
        assert len(r["build_s"]) == 2 and len(r["import_s"]) == 2
        for kind in ("cold_ms", "warm_ms", "cold_cpu_ms", "warm_cpu_ms"):
            t = r[kind]
            assert set(t) == set(doc["stages"])
            assert all(v >= -0.01 for v in t.values()), (kind, t)
        t = r["warm_ms"]
        # each timer was reached (a zero would mean it missed the stage it names)
        assert all(t[k] > 0 for k in ("read", "inpaint", "estimate", "score", *parts)), t
        assert t["estimate.emphasis"] + t["estimate.network"] <= t["estimate"] + 0.01
        assert t["score.prepare"] + t["score.engine"] <= t["score"] + 0.01
        assert abs(t["decide"] - (t["inpaint"] + t["estimate"] + t["score"])) < 0.01
        # Pipeline.run timed whole covers the read, the stages and the pipeline's own checks
        for kind in ("cold_ms", "warm_ms", "cold_cpu_ms", "warm_cpu_ms"):
            assert r[kind]["run"] >= r[kind]["total"] - 0.01, (kind, r[kind])
    (v,) = doc["verdicts"]  # one per warmed row, no target at 160x120
    assert v["threads"] == "1"
    assert v["warm_target_ms"] is None and v["cold_target_ms"] == 300.0
    assert v["judged_on"] == "run"  # the targets are judged on Pipeline.run, not on the sum
    assert v["warm_ms"] == rows[0]["warm_ms"]["run"] and v["cold_ms"] == rows[0]["cold_ms"]["run"]
    assert "estimate.network" in proc.stdout and "cold frame" in proc.stdout


def test_bench_pipeline_bad_options_fail_in_one_line(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("scorer: {type: stiffness_fge}\n")
    for args, words in (
        (("--sizes", "12x12"), "--sizes"),
        (("--sizes", "4096x64"), "16-2048 px"),  # was a pydantic traceback, exit 1
        (("--threads", "0"), "--threads"),
        (("--config", str(bad)), "sensor"),
        (("--config", str(tmp_path / "none.yaml")), "not found"),
    ):
        proc = _run(*args, "--out", str(tmp_path / "x.json"))
        assert proc.returncode == 2, (args, proc.stderr)
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and words in lines[0], (args, proc.stderr)
    assert not (tmp_path / "x.json").exists()
