"""Run gentlegrasp's console entry point in-process, for the CLI tests."""

from __future__ import annotations

from typing import Any

from gentlegrasp.cli import main


def run_main(args: list[Any], capsys: Any) -> tuple[int, str, str]:
    """``main(args)`` in this process; returns (exit status, stdout, stderr). Any exception
    other than SystemExit escapes and fails the test with its traceback."""
    capsys.readouterr()
    try:
        main([str(a) for a in args])
        code = 0
    except SystemExit as e:
        code = e.code if isinstance(e.code, int) else 1
    out, err = capsys.readouterr()
    return code, out, err


#: A small `gentlegrasp run` pipeline: PyBullet, 96 x 96 SR305, oracle map, the re-rank scorer
#: compared with FGE, one executed grasp on an unknown item (shared by the demo and viewer tests).
RUN_PIPELINE_YAML = """
backend: {type: pybullet}
sensor: {type: sr305, width: 96, height: 96}
estimator: {type: ground_truth}
scorer: {type: stiffness_fge, contact_source: segmentation, single_score: graspability,
         rerank: mean_stiffness, rerank_pool: 10, orientations: 8}
compare:
  fge: {type: fge, contact_source: segmentation, orientations: 8}
scene: {mode: table, split: unknown, seed: 0}
execute: {enabled: true, force: 62.5}
"""
