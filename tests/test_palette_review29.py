"""Review 29 D6: figure8, figure6 and the viewer's "all scorers" view give every configuration
its own colour, for any number of them (tab10 repeated after 10, figure6's 6 names and the
viewer's 8 cycled); figure8's legend lies outside the axes (it covered the bars); and the
oracle rows are marked ``(oracle)`` in the figures' legends and the viewer as in the tables."""

from __future__ import annotations

import json

import numpy as np
import pytest

from gentlegrasp._palette import NAMED, distinct_colours, lab

SCORERS = ["rerank", "fge", "mine", "stiffest", "s4"]
ESTIMATORS = ["pix2stiffness", "ground_truth", "blind", "mydepth", "e4"]


def _min_delta_e(rgbs) -> float:
    L = lab(np.array(rgbs))
    d = np.linalg.norm(L[:, None] - L[None], axis=-1)
    np.fill_diagonal(d, np.inf)
    return float(d.min())


def test_palette_is_distinct_for_any_number_and_stable_in_its_prefix():
    assert len({name for name, _ in NAMED}) == len(NAMED)
    for n in (1, 10, 25, 60, 744):
        got = distinct_colours(n)
        assert len(got) == n
        assert len({c for _, c in got}) == n and len({name for name, _ in got}) == n
        assert got == distinct_colours(n + 7)[:n]  # a configuration keeps its colour
    # far apart where it matters: CIELAB distance (reference sRGB -> Lab: red is L 53, a 80)
    np.testing.assert_allclose(lab(np.array([255, 0, 0])), [53.24, 80.09, 67.20], atol=0.05)
    assert _min_delta_e([c for _, c in distinct_colours(40)]) > 25
    assert distinct_colours(745)[-1] == distinct_colours(1)[0]  # past 744 it starts again


def _summary(oracle_estimator: str = "ground_truth") -> dict:
    configs = []
    for e in ESTIMATORS:
        for k, s in enumerate(SCORERS):
            v = {"value": 5.0 + k, "lo": 4.0 + k, "hi": 6.0 + k}
            configs.append(
                {
                    "scorer": s,
                    "estimator": e,
                    "per_item": {"box": {"deformation_rate_pct": v}},
                    "overall": {"deformation_rate_pct": v},
                    "oracle": ["estimator"] if e == oracle_estimator else [],
                }
            )
    return {"configs": configs, "mode": "single", "scenes": 3}


@pytest.fixture
def kept_figures(monkeypatch):
    """The matplotlib figures the figure functions draw, kept instead of closed."""
    import matplotlib.pyplot as plt

    kept = []
    monkeypatch.setattr(plt, "close", lambda fig=None: kept.append(fig))
    yield kept
    monkeypatch.undo()
    for f in kept:
        plt.close(f)


def test_figure8_colours_legend_outside_and_oracle_rows(tmp_path, kept_figures):
    from gentlegrasp.evaluation._figures import figure8

    s = _summary()
    figure8(s, tmp_path / "f8.png")
    assert (tmp_path / "f8.png").stat().st_size > 1000
    (fig,) = kept_figures
    ax = fig.axes[0]
    n = len(s["configs"])  # 25 configurations
    # each configuration's bars (box and all) share one colour, and no two share it
    from matplotlib.container import BarContainer

    bars = [p for c in ax.containers if isinstance(c, BarContainer) for p in c.patches]
    assert len(bars) == 2 * n
    colours = [tuple(np.round(p.get_facecolor()[:3], 4)) for p in bars]
    assert len(set(colours)) == n
    assert colours[0::2] == colours[1::2]
    # the legend lies beside the axes, not over the bars
    fig.canvas.draw()
    r = fig.canvas.get_renderer()
    leg, box = ax.get_legend().get_window_extent(r), ax.get_window_extent(r)
    assert leg.x0 >= box.x1
    texts = [t.get_text() for t in ax.get_legend().get_texts()]
    assert len(texts) == n and "fge / ground_truth (oracle)" in texts and "fge / blind" in texts
    assert sum("(oracle)" in t for t in texts) == len(SCORERS)
    assert "(oracle): handed the simulator's ground truth" in ax.get_legend().get_title().get_text()


def test_figure6_colours_and_oracle_labels(tmp_path, kept_figures, monkeypatch):
    from gentlegrasp import viz
    from gentlegrasp.evaluation._figures import figure6

    drawn = []
    real = viz.draw_grasps
    monkeypatch.setattr(
        viz, "draw_grasps", lambda *a, **k: drawn.append(list(k["colors"])) or real(*a, **k)
    )
    H = W = 24
    scorers = [f"s{k}" for k in range(12)]
    grasp = {"row": 12, "col": 12, "angle_deg": 30.0, "opening_mm": 40.0, "depth_m": 0.5}
    scene = {
        "scene": 0,
        "title": "scene 0",
        "images": {
            "depth": np.full((H, W), 0.5, np.float32),
            "stiffness_gt": np.full((H, W), 0.5, np.float32),
            "fx": 50.0,
        },
        "grasps": {s: grasp for s in scorers},
    }
    figure6(
        [scene],
        tmp_path / "f6.png",
        scorers=scorers,
        estimators=["ground_truth", "blind"],
        finger_width=0.02,
        finger_thickness=0.01,
        oracle_scorers=["s3"],
        oracle_estimators=["ground_truth"],
    )
    (cols,) = drawn
    assert len(set(cols)) == len(scorers)  # 6 colours cycled before
    (fig,) = kept_figures
    (leg,) = fig.legends
    texts = [t.get_text() for t in leg.get_texts()]
    assert texts[0] == "s0 (red)" and texts[3] == "s3 (oracle) (magenta)" and len(texts) == 12
    ylabels = [ax.get_ylabel() for ax in fig.axes]
    assert "est. (ground_truth (oracle))" in ylabels and "est. (blind)" in ylabels


def _evaluation(root):
    """A hand-made evaluation folder: one scene with a frame and 25 scorer x estimator
    attempts; ground_truth is an oracle in the manifest's stages."""
    sd = root / "scenes"
    sd.mkdir(parents=True)
    stages = {
        "scorers": [{"label": s, "oracle": False} for s in SCORERS],
        "estimators": [{"label": e, "oracle": e == "ground_truth"} for e in ESTIMATORS],
    }
    (root / "manifest.json").write_text(
        json.dumps({"format": "gentlegrasp.evaluate/1", "stages": stages})
    )
    H, W, fx = 40, 48, 50.0
    depth = np.full((H, W), 0.6, np.float32)
    depth[10:30, 12:36] = 0.5
    np.savez_compressed(sd / "000000.npz", depth=depth, fx=np.float64(fx))
    attempts = [
        {
            "scene": 0,
            "scorer": s,
            "estimator": e,
            "attempt": 0,
            "item": "box",
            "success": True,
            "reason": "ok",
            "grasp": {
                "row": 20,
                "col": 24,
                "angle_deg": 9.0 * k,
                "opening_mm": 90.0,
                "depth_m": 0.52,
                "score": 0.5,
            },
        }  # fmt: skip
        for k, (e, s) in enumerate((e, s) for e in ESTIMATORS for s in SCORERS)
    ]
    (sd / "000000.json").write_text(
        json.dumps({"scene": 0, "items": ["box"], "attempts": attempts})
    )


def test_viewer_all_scorers_colours_and_oracle_labels(tmp_path):
    from gentlegrasp.viewer import serve

    ev = tmp_path / "eval"
    _evaluation(ev)
    s = serve(ev, port=0, block=False)
    try:
        v = s.gentlegrasp["view"]
        labels = [e["label"] for e in v.entries]
        assert len(labels) == 25 and "fge / ground_truth (oracle)" in labels
        assert "fge / blind" in labels and sum("(oracle)" in x for x in labels) == 5
        assert len({tuple(e["colour"]) for e in v.entries}) == 25  # 8 cycled before
        legend = v.score_legend.content
        names = [part.split(" = ")[0] for part in legend.split(": ", 1)[1].split(", ")]
        assert len(names) == 25 and len(set(names)) == 25, legend
        assert "red = rerank / pix2stiffness" in legend
        assert "= fge / ground_truth (oracle)" in legend
    finally:
        s.stop()
