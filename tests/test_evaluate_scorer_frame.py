"""Review 20 D3: explicit ``heights`` in an ``evaluate grasps --scorer`` YAML that are more
pixel-levels than the FGE scorers score one frame at (2^27) read as the plugin's failure
(``--scorer sc3000: scorer 'fge' (plugin ...) failed in scorer.score(): ValueError: ...``) once
the first scene was being scored. The scorer factory's ``frame_problem`` is now asked for the
run's ``--size`` while the options are checked, before any scene: bad input, exit 2, one line
naming the YAML file and the key, nothing written."""

from __future__ import annotations

import pytest
from _cli_helpers import error_line, run_main

from gentlegrasp.errors import ConfigError
from gentlegrasp.evaluation._cli import build_args

BUDGET = 2**27  # the FGE scorers' MAX_PIXEL_LEVELS, written out: the test's own number


def _yaml(tmp_path, n: int, scorer: str = "fge"):
    p = tmp_path / f"sc{n}.yaml"
    heights = ", ".join(f"{0.001 + 1e-5 * i:.5f}" for i in range(n))
    p.write_text(f"type: {scorer}\ncontact_source: depth\nheights: [{heights}]\n")
    return p


@pytest.mark.parametrize("scorer", ["fge", "stiffness_fge", "stiffness_stability", "rerank"])
def test_heights_over_the_budget_are_refused_before_any_scene(tmp_path, capsys, scorer):
    n = BUDGET // (256 * 256) + 952  # 3000
    sc = _yaml(tmp_path, n, scorer)
    out = tmp_path / "ev"
    argv = [
        "evaluate", "grasps", "--backend", "pybullet", "--mode", "single", "--scenes", "1",
        "--scorer", sc, "--estimator", "constant", "--no-progress", "--out", out,
    ]  # fmt: skip
    line = error_line(*run_main(argv, capsys))
    assert line == (
        f"error: {sc}: heights (3000) on a 256 x 256 frame are {3000 * 256 * 256:,} "
        f"pixel-levels, above the {BUDGET:,} one frame is scored at (about 1.2 GB of memory); "
        "use at most 2048 heights here"
    )
    assert not out.exists()


def test_the_budget_follows_size_and_is_exact(tmp_path):
    """2048 heights fit 256 x 256 exactly (2^27 pixel-levels), 2049 do not; 3000 fit --size
    128. Nothing runs here: build_args only checks."""
    kw = {"backend": "pybullet", "estimators": ["constant"], "mode": "single"}
    build_args(scorers=[str(_yaml(tmp_path, 2048))], size=256, **kw)
    build_args(scorers=[str(_yaml(tmp_path, 3000))], size=128, **kw)
    with pytest.raises(ConfigError, match=r"heights \(2049\) on a 256 x 256 frame"):
        build_args(scorers=[str(_yaml(tmp_path, 2049))], size=256, **kw)
    with pytest.raises(ConfigError, match=r"use at most 512 heights here"):
        build_args(scorers=[str(_yaml(tmp_path, 3000))], size=512, **kw)
