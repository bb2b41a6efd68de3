"""Tables from attempt records: per item and overall, with seeded paired bootstrap intervals.

Every statistic is a ratio of per-scene sums, ``sum_s num_s / sum_s den_s`` (a mean over the
attempts of the scenes, or a mean over episodes); its 95 % interval is the percentile interval
of the same ratio over ``B`` resamples of the scenes with replacement. The resampled scene
indices are drawn once, ``numpy.random.default_rng(seed).integers(0, n, size=(B, n))``, and used
for every scorer and statistic (paired: a resample takes the same scenes for all of them).
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Callable, Iterable
from typing import Any

import numpy as np

__all__ = [
    "METRICS",
    "bootstrap_indices",
    "bootstrap_ratio",
    "config_label",
    "mark_oracles",
    "summarise",
    "summary_csv",
    "summary_markdown",
]

BOOTSTRAP_RESAMPLES = 2000
#: ``|a - b| <= tol`` counts as a tie in the paired comparison.
TIE_TOL = {"mean_of_stiffness": 1e-3, "deformation_rate_pct": 0.1, "success_rate": 1e-9}
#: Whether larger is better, per statistic used for win/tie/loss.
HIGHER_IS_BETTER = {"mean_of_stiffness": True, "deformation_rate_pct": False, "success_rate": True}


def bootstrap_indices(n: int, *, resamples: int = BOOTSTRAP_RESAMPLES, seed: int = 0) -> np.ndarray:
    """(resamples, n) int64 scene indices drawn with replacement, seeded."""
    return np.random.default_rng(seed).integers(0, n, size=(resamples, n))


def bootstrap_ratio(
    num: np.ndarray, den: np.ndarray, idx: np.ndarray, *, level: float = 0.95
) -> tuple[float | None, float | None, float | None]:
    """``(value, lo, hi)`` of ``sum(num) / sum(den)`` and its percentile interval.

    Args:
        num, den: (n,) per-scene numerator and denominator (e.g. sum and count of a value).
        idx: (B, n) resampled scene indices (:func:`bootstrap_indices`).
        level: interval coverage.

    Resamples with a zero denominator are left out; None where no scene has a denominator.
    """
    num, den = np.asarray(num, np.float64), np.asarray(den, np.float64)
    if den.sum() <= 0:
        return None, None, None
    value = float(num.sum() / den.sum())
    d = den[idx].sum(axis=1)
    ok = d > 0
    stats = num[idx].sum(axis=1)[ok] / d[ok]
    a = (1.0 - level) / 2.0 * 100.0
    lo, hi = np.percentile(stats, [a, 100.0 - a])
    return value, float(lo), float(hi)


def bootstrap_paired_difference(
    num_a: np.ndarray,
    den_a: np.ndarray,
    num_b: np.ndarray,
    den_b: np.ndarray,
    idx: np.ndarray,
    *,
    level: float = 0.95,
) -> tuple[float | None, float | None, float | None]:
    """``(value, lo, hi)`` of the paired difference ``sum(num_a)/sum(den_a) -
    sum(num_b)/sum(den_b)`` of two configurations on the same scenes: each resample draws the
    same scenes (``idx``) for both, so the interval is that of the paired difference.
    Resamples where either denominator is zero are left out; None where one never counts."""
    arrs = [np.asarray(x, np.float64) for x in (num_a, den_a, num_b, den_b)]
    na, da, nb, db = arrs
    if da.sum() <= 0 or db.sum() <= 0:
        return None, None, None
    value = float(na.sum() / da.sum() - nb.sum() / db.sum())
    sa, sb = da[idx].sum(axis=1), db[idx].sum(axis=1)
    ok = (sa > 0) & (sb > 0)
    stats = na[idx].sum(axis=1)[ok] / sa[ok] - nb[idx].sum(axis=1)[ok] / sb[ok]
    a = (1.0 - level) / 2.0 * 100.0
    lo, hi = np.percentile(stats, [a, 100.0 - a])
    return value, float(lo), float(hi)


def _b(x: Any) -> float:
    return 1.0 if x else 0.0


#: name -> per-attempt value (None = the attempt does not count for this statistic).
METRICS: dict[str, Callable[[dict[str, Any]], float | None]] = {
    # Table 2: mean of ground-truth stiffness under the chosen grasp (eqs 13-14).
    "mean_of_stiffness": lambda r: r["mean_of_stiffness"],
    # Tables 3/4: eq 15 on contacts that did not slip (None otherwise).
    "deformation_rate_pct": lambda r: r["deformation_rate_pct"],
    # Slip among the attempts in which both pads touched the item.
    "slip_rate": lambda r: _b(r["slipped"]) if r["l_c_mm"] else None,
    "drop_rate": lambda r: _b(r["dropped"]) if r["l_c_mm"] else None,
    "success_rate": lambda r: _b(r["success"]),
}


def _per_scene(
    records: list[dict[str, Any]], scenes: list[int], f: Callable[[dict], float | None]
) -> tuple[np.ndarray, np.ndarray]:
    pos = {s: k for k, s in enumerate(scenes)}
    num, den = np.zeros(len(scenes)), np.zeros(len(scenes))
    for r in records:
        v = f(r)
        if v is None:
            continue
        k = pos[r["scene"]]
        num[k] += float(v)
        den[k] += 1.0
    return num, den


def _entry(value, lo, hi, n) -> dict[str, Any]:
    return {"value": value, "lo": lo, "hi": hi, "n": int(n)}


def _stats_block(
    records: list[dict[str, Any]], scenes: list[int], idx: np.ndarray
) -> dict[str, Any]:
    out: dict[str, Any] = {
        "attempts": len(records),
        "backend_errors": sum(r["reason"] == "backend_error" for r in records),
    }
    for name, f in METRICS.items():
        num, den = _per_scene(records, scenes, f)
        out[name] = _entry(*bootstrap_ratio(num, den, idx), den.sum())
    return out


def _win_tie_loss(
    mine: list[dict[str, Any]],
    ref: list[dict[str, Any]],
    scenes: list[int],
    idx: np.ndarray | None = None,
) -> dict[str, Any]:
    """Per statistic: scenes won / tied / lost against ``ref`` and, with ``idx``, the paired
    bootstrap difference (``difference``: this minus the reference, with its interval)."""
    out: dict[str, Any] = {}
    diff: dict[str, Any] = {}
    for name in TIE_TOL:
        a_num, a_den = _per_scene(mine, scenes, METRICS[name])
        b_num, b_den = _per_scene(ref, scenes, METRICS[name])
        if idx is not None:
            d = bootstrap_paired_difference(a_num, a_den, b_num, b_den, idx)
            diff[name] = _entry(*d, min(a_den.sum(), b_den.sum()))
        w = t = loss = 0
        for k in range(len(scenes)):
            if a_den[k] == 0 or b_den[k] == 0:
                continue
            a, b = a_num[k] / a_den[k], b_num[k] / b_den[k]
            if abs(a - b) <= TIE_TOL[name]:
                t += 1
            elif (a > b) == HIGHER_IS_BETTER[name]:
                w += 1
            else:
                loss += 1
        out[name] = {"win": w, "tie": t, "loss": loss}
    if idx is not None:
        out["difference"] = diff
    return out


def summarise(
    records: list[dict[str, Any]],
    episodes: list[dict[str, Any]],
    *,
    scenes: list[int],
    scorers: list[str],
    estimators: list[str],
    items: Iterable[str],
    mode: str,
    seed: int,
    resamples: int = BOOTSTRAP_RESAMPLES,
) -> dict[str, Any]:
    """The summary of a run: for every (scorer, estimator), overall and per item, each
    statistic of :data:`METRICS` with its bootstrap interval; in clutter also attempts per item,
    failed attempts per episode and the items left; win/tie/loss per scene against the first
    scorer with the same estimator. Depends only on the records (not on workers or resume)."""
    idx = bootstrap_indices(len(scenes), resamples=resamples, seed=seed)
    items = sorted(set(items) | {r["item"] for r in records if r["item"]})
    configs = []
    for est in estimators:
        for sc in scorers:
            mine = [r for r in records if r["scorer"] == sc and r["estimator"] == est]
            block: dict[str, Any] = {
                "scorer": sc,
                "estimator": est,
                "overall": _stats_block(mine, scenes, idx),
                "per_item": {
                    it: _stats_block([r for r in mine if r["item"] == it], scenes, idx)
                    for it in items
                    if any(r["item"] == it for r in mine)
                },
            }
            if mode == "clutter":
                eps = [e for e in episodes if e["scorer"] == sc and e["estimator"] == est]
                pos = {s: k for k, s in enumerate(scenes)}
                n = len(scenes)
                att, ini, fail, one = np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n)
                picked, left, fell = np.zeros(n), np.zeros(n), np.zeros(n)
                for e in eps:
                    k = pos[e["scene"]]
                    att[k], ini[k], fail[k], one[k] = (
                        e["attempts"],
                        len(e["initial"]),
                        e["failed_attempts"],
                        1.0,
                    )
                    picked[k], left[k], fell[k] = (
                        len(e["picked"]),
                        len(e["left"]),
                        len(e["fell_out"]),
                    )
                block["clutter"] = {
                    "episodes": int(one.sum()),
                    "attempts_per_item": _entry(*bootstrap_ratio(att, ini, idx), ini.sum()),
                    "failed_attempts": _entry(*bootstrap_ratio(fail, one, idx), one.sum()),
                    "picked_rate": _entry(*bootstrap_ratio(picked, ini, idx), ini.sum()),
                    "items_picked": int(picked.sum()),
                    "items_fell_out": int(fell.sum()),
                    "items_left": int(left.sum()),
                    "left": {str(e["scene"]): e["left"] for e in eps if e["left"]},
                    "episodes_at_cap": int(sum(e["reached_cap"] for e in eps)),
                }
            if sc != scorers[0]:
                ref = [r for r in records if r["scorer"] == scorers[0] and r["estimator"] == est]
                block["vs_first"] = {"against": scorers[0], **_win_tie_loss(mine, ref, scenes, idx)}
            configs.append(block)
    return {
        "format": "gentlegrasp.evaluate.summary/1",
        "mode": mode,
        "scenes": len(scenes),
        "attempts": len(records),
        "bootstrap": {"resamples": resamples, "seed": seed, "level": 0.95, "over": "scenes"},
        "configs": configs,
    }


def mark_oracles(summary: dict[str, Any]) -> None:
    """Each config's ``oracle``: which of its stages (``scorer``, ``estimator``) were handed the
    ground truth, from the ``oracle`` of ``summary["stages"]`` (:func:`stage_provenance`)."""
    stages = summary.get("stages", {})
    kinds = ("scorer", "estimator")
    got = {k: {s["label"] for s in stages.get(f"{k}s", []) if s.get("oracle")} for k in kinds}
    for c in summary["configs"]:
        c["oracle"] = [k for k in kinds if c[k] in got[k]]


def config_label(c: dict[str, Any], kind: str) -> str:
    """A config's ``scorer`` or ``estimator`` as tables show it: ``LABEL (oracle)`` for a stage
    that was handed the ground truth (:func:`mark_oracles`)."""
    from ..truth import oracle_label

    return oracle_label(c[kind], kind in c.get("oracle", ()))


# ----------------------------------------------------------------------------- tables
_COLUMNS = [
    ("mean_of_stiffness", "mean of stiffness", ".4f"),
    ("deformation_rate_pct", "deformation %", ".2f"),
    ("slip_rate", "slip", ".0%"),
    ("success_rate", "success", ".0%"),
]


def _fmt(e: dict[str, Any] | None, spec: str) -> str:
    if not e or e["value"] is None:
        return "n/a"
    return f"{format(e['value'], spec)} [{format(e['lo'], spec)}, {format(e['hi'], spec)}]"


def summary_markdown(summary: dict[str, Any], *, title: str = "") -> str:
    """Markdown tables: overall per config, per item per statistic, clutter and win/tie/loss."""
    lines = [f"# {title or 'gentlegrasp evaluate grasps'}", ""]
    lines.append(
        f"{summary['mode']} mode, {summary['scenes']} scene(s), {summary['attempts']} attempt(s); "
        "values with bootstrap 95 % intervals over scenes "
        f"({summary['bootstrap']['resamples']} paired resamples)."
    )
    lines.append("")
    lines.append("## Overall")
    lines.append("")
    head = ["scorer", "estimator", "attempts"] + [c[1] for c in _COLUMNS]
    lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for c in summary["configs"]:
        o = c["overall"]
        row = [config_label(c, "scorer"), config_label(c, "estimator"), str(o["attempts"])]
        row += [_fmt(o[k], s) for k, _, s in _COLUMNS]
        lines.append("| " + " | ".join(row) + " |")
    if any(c.get("oracle") for c in summary["configs"]):
        lines += ["", "(oracle): the stage was handed the simulator's ground truth."]
    if summary["mode"] == "clutter":
        lines += ["", "## Clutter episodes", ""]
        head = ["scorer", "estimator", "episodes", "attempts per item", "failed attempts",
                "picked", "fell out", "left in bin", "at cap"]  # fmt: skip
        lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for c in summary["configs"]:
            k = c["clutter"]
            lines.append(
                "| "
                + " | ".join(
                    [
                        c["scorer"],
                        c["estimator"],
                        str(k["episodes"]),
                        _fmt(k["attempts_per_item"], ".2f"),
                        _fmt(k["failed_attempts"], ".2f"),
                        str(k["items_picked"]),
                        str(k["items_fell_out"]),
                        str(k["items_left"]),
                        str(k["episodes_at_cap"]),
                    ]  # fmt: skip
                )
                + " |"
            )
        for c in summary["configs"]:
            for scene, names in c["clutter"]["left"].items():
                lines.append(
                    f"- {c['scorer']}/{c['estimator']}, scene {scene}: left {', '.join(names)}"
                )
    items = sorted({it for c in summary["configs"] for it in c["per_item"]})
    for key, name, spec in _COLUMNS[:2]:
        lines += ["", f"## Per item: {name}", ""]
        labels = [f"{c['scorer']}/{c['estimator']}" for c in summary["configs"]]
        lines += ["| item | " + " | ".join(labels) + " |", "|---|" + "---|" * len(labels)]
        for it in items:
            cells = [_fmt(c["per_item"].get(it, {}).get(key), spec) for c in summary["configs"]]
            lines.append(f"| {it} | " + " | ".join(cells) + " |")
    vs = [c for c in summary["configs"] if "vs_first" in c]
    if vs:
        lines += ["", "## Paired per scene against the first scorer (win / tie / loss)", ""]
        head = ["scorer", "estimator", "against"] + list(TIE_TOL)
        lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for c in vs:
            v = c["vs_first"]
            cells = [f"{v[k]['win']} / {v[k]['tie']} / {v[k]['loss']}" for k in TIE_TOL]
            lines.append(
                "| " + " | ".join([c["scorer"], c["estimator"], v["against"], *cells]) + " |"
            )
        with_diff = [c for c in vs if c["vs_first"].get("difference")]
        if with_diff:
            lines += [
                "",
                "## Paired difference against the first scorer (this - first, 95 % interval)",
                "",
            ]
            lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
            specs = {"mean_of_stiffness": "+.4f", "deformation_rate_pct": "+.2f"}
            for c in with_diff:
                v = c["vs_first"]
                cells = [
                    _fmt(v["difference"].get(k), specs.get(k, "+.0%"))
                    for k in TIE_TOL  # success: percentage points
                ]
                lines.append(
                    "| " + " | ".join([c["scorer"], c["estimator"], v["against"], *cells]) + " |"
                )
    return "\n".join(lines) + "\n"


def summary_csv(summary: dict[str, Any]) -> str:
    """One row per (scorer, estimator, item or 'all', statistic): value, lo, hi, n."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["scorer", "estimator", "item", "statistic", "value", "lo", "hi", "n"])

    def put(c: dict[str, Any], item: str, name: str, e: dict[str, Any]) -> None:
        cells = ["" if e[k] is None or (isinstance(e[k], float) and math.isnan(e[k])) else e[k]
                 for k in ("value", "lo", "hi")]  # fmt: skip
        w.writerow([c["scorer"], c["estimator"], item, name, *cells, e["n"]])

    for c in summary["configs"]:
        for name in METRICS:
            put(c, "all", name, c["overall"][name])
        if "clutter" in c:
            for name in ("attempts_per_item", "failed_attempts", "picked_rate"):
                put(c, "all", name, c["clutter"][name])
        for it, block in c["per_item"].items():
            for name in METRICS:
                put(c, it, name, block[name])
    return buf.getvalue()
