"""Tables from attempt records: per item and overall, with seeded bootstrap intervals.

Every statistic is a ratio of per-scene sums, ``sum_s num_s / sum_s den_s`` (a mean over the
attempts of the scenes, or a mean over episodes); its 95 % interval is the percentile interval
of the same ratio over ``B`` resamples of the scenes with replacement. The resampled scene
indices are drawn once, ``numpy.random.default_rng(seed).integers(0, n, size=(B, n))``, and used
for every scorer and statistic (a resample takes the same scenes for all of them).

A comparison against the first scorer is paired: it is taken over the scenes (clutter: the
episodes, one per scene) in which the statistic is defined for both configurations, and its
interval resamples those paired scenes (:func:`bootstrap_paired_difference`). A scorer that
abstains in a scene (``no_grasp``) is compared only where it grasped, and the tables show how
many scenes each value is over (``n``) and its grasp rate.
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
    "console_tables",
    "mark_oracles",
    "summarise",
    "summary_csv",
    "summary_markdown",
]

BOOTSTRAP_RESAMPLES = 2000
#: Fewest scenes with data for a bootstrap interval (fewer: ``lo`` / ``hi`` None, "no
#: interval" in the tables, no whisker in figure8.png).
MIN_INTERVAL_SCENES = 2
#: ``|a - b| <= tol`` counts as a tie in the paired comparison.
TIE_TOL = {
    "mean_of_stiffness": 1e-3,
    "mean_of_stiffness_held": 1e-3,
    "deformation_rate_pct": 0.1,
    "closure_mm": 0.1,
    "success_rate": 1e-9,
}
#: Clutter only: the paired per-episode statistics of ``vs_first`` that are not per-attempt
#: (:data:`METRICS`) but per episode; a tie is the same count.
EPISODE_TIE_TOL = {"failed_attempts": 0.0}
#: Whether larger is better, per statistic used for win/tie/loss.
HIGHER_IS_BETTER = {
    "mean_of_stiffness": True,
    "mean_of_stiffness_held": True,
    "deformation_rate_pct": False,
    "closure_mm": False,
    "success_rate": True,
    "failed_attempts": False,
}
#: ``reason`` of an attempt in which the scorer returned no grasp (``_episode.NO_GRASP``).
_NO_GRASP = "no_grasp"
#: ``reason`` of an attempt whose ``backend.execute`` raised (``_episode.BACKEND_ERROR``):
#: nothing was executed, so it is a failed attempt with no grasp and no stiffness credit.
_BACKEND_ERROR = "backend_error"


def _executed(r: dict[str, Any]) -> bool:
    """Whether a grasp was executed in attempt ``r``: the scorer returned one and the backend
    did not raise (not ``no_grasp``, not ``backend_error``)."""
    return r["reason"] not in (_NO_GRASP, _BACKEND_ERROR)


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
    No interval (lo, hi None) where fewer than :data:`MIN_INTERVAL_SCENES` scenes have one,
    the rule of :func:`bootstrap_paired_difference`: one scene resampled (however many attempts
    it holds) gives a zero-width interval that says nothing about the spread over scenes.
    """
    num, den = np.asarray(num, np.float64), np.asarray(den, np.float64)
    if den.sum() <= 0:
        return None, None, None
    value = float(num.sum() / den.sum())
    if int((den > 0).sum()) < MIN_INTERVAL_SCENES:
        return value, None, None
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
    *,
    resamples: int = BOOTSTRAP_RESAMPLES,
    seed: int = 0,
    level: float = 0.95,
) -> tuple[float | None, float | None, float | None, int]:
    """``(value, lo, hi, n)``: the paired difference of configuration a minus b over the ``n``
    scenes where both are defined (``den_a > 0`` and ``den_b > 0``), ``sum(num_a)/sum(den_a) -
    sum(num_b)/sum(den_b)`` over those scenes, and its percentile interval from ``resamples``
    resamples of those ``n`` scenes with replacement
    (``default_rng(seed).integers(0, n, size=(resamples, n))``, both sides drawn together).

    A scene where only one side is defined (e.g. a scorer that returned no grasp, or a grasp
    that slipped and so has no deformation) does not enter the difference. Value None where no
    scene is defined for both; no interval (lo, hi None) from fewer than 2 paired scenes: one
    scene's difference resampled is a zero-width interval that says nothing about the spread.
    """
    na, da, nb, db = (np.asarray(x, np.float64) for x in (num_a, den_a, num_b, den_b))
    both = (da > 0) & (db > 0)
    n = int(both.sum())
    if n == 0:
        return None, None, None, 0
    na, da, nb, db = na[both], da[both], nb[both], db[both]
    value = float(na.sum() / da.sum() - nb.sum() / db.sum())
    if n < MIN_INTERVAL_SCENES:
        return value, None, None, n
    idx = bootstrap_indices(n, resamples=resamples, seed=seed)
    stats = na[idx].sum(axis=1) / da[idx].sum(axis=1) - nb[idx].sum(axis=1) / db[idx].sum(axis=1)
    a = (1.0 - level) / 2.0 * 100.0
    lo, hi = np.percentile(stats, [a, 100.0 - a])
    return value, float(lo), float(hi), n


def _b(x: Any) -> float:
    return 1.0 if x else 0.0


def _closure_mm(r: dict[str, Any]) -> float | None:
    """``l_c_mm - l_g_mm`` where eq 15 is defined (a record without both widths: None)."""
    lc, lg = r.get("l_c_mm"), r.get("l_g_mm")
    if r["deformation_rate_pct"] is None or lc is None or lg is None:
        return None
    return float(lc) - float(lg)


#: name -> per-attempt value (None = the attempt does not count for this statistic).
METRICS: dict[str, Callable[[dict[str, Any]], float | None]] = {
    # Attempts in which a grasp was executed (the rest: no_grasp, the scorer returned none, and
    # backend_error, the backend raised: nothing executed).
    "grasp_rate": lambda r: _b(_executed(r)),
    # Table 2: mean of ground-truth stiffness under the chosen grasp (eqs 13-14), every executed
    # grasp (a backend_error record of an older run may carry a value: not counted).
    "mean_of_stiffness": lambda r: r["mean_of_stiffness"] if _executed(r) else None,
    # The same over the held grasps only (success: lifted and still held at the end), so that
    # a grasp that missed, slipped or dropped the item earns no stiffness credit.
    "mean_of_stiffness_held": lambda r: r["mean_of_stiffness"] if r["success"] else None,
    # Tables 3/4: eq 15 on contacts that did not slip (None otherwise).
    "deformation_rate_pct": lambda r: r["deformation_rate_pct"],
    # Eq 15's numerator alone, l_c - l_g in mm, on the same slip-free records: how far the item
    # was squeezed, which eq 15 divides by the contact width l_c (a wider grasp lowers eq 15
    # at the same squeeze: review 36 D2).
    "closure_mm": _closure_mm,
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
        "backend_errors": sum(r["reason"] == _BACKEND_ERROR for r in records),
    }
    for name, f in METRICS.items():
        num, den = _per_scene(records, scenes, f)
        out[name] = _entry(*bootstrap_ratio(num, den, idx), den.sum())
    return out


def _win_tie_loss(
    mine: list[dict[str, Any]],
    ref: list[dict[str, Any]],
    scenes: list[int],
    *,
    resamples: int = BOOTSTRAP_RESAMPLES,
    seed: int = 0,
) -> dict[str, Any]:
    """Per statistic of :data:`TIE_TOL`: the scenes won / tied / lost against ``ref`` and the
    paired difference (``difference``: this minus the reference, its interval and ``n``), both
    over the scenes (clutter: episodes) where the statistic is defined for both."""
    out: dict[str, Any] = {}
    diff: dict[str, Any] = {}
    for name in TIE_TOL:
        a = _per_scene(mine, scenes, METRICS[name])
        b = _per_scene(ref, scenes, METRICS[name])
        diff[name], out[name] = _paired(name, TIE_TOL[name], a, b, resamples, seed)
    out["difference"] = diff
    return out


def _paired(
    name: str,
    tol: float,
    a: tuple[np.ndarray, np.ndarray],
    b: tuple[np.ndarray, np.ndarray],
    resamples: int,
    seed: int,
) -> tuple[dict[str, Any], dict[str, int]]:
    """The paired difference entry and the win / tie / loss of per-scene ``(num, den)`` a
    against b, over the scenes where both have a denominator."""
    (a_num, a_den), (b_num, b_den) = a, b
    v, lo, hi, n = bootstrap_paired_difference(
        a_num, a_den, b_num, b_den, resamples=resamples, seed=seed
    )
    w = t = loss = 0
    for k in np.flatnonzero((a_den > 0) & (b_den > 0)):
        x, y = a_num[k] / a_den[k], b_num[k] / b_den[k]
        if abs(x - y) <= tol:
            t += 1
        elif (x > y) == HIGHER_IS_BETTER[name]:
            w += 1
        else:
            loss += 1
    return _entry(v, lo, hi, n), {"win": w, "tie": t, "loss": loss}


def _episode_arrays(
    episodes: list[dict[str, Any]], scenes: list[int], key: str
) -> tuple[np.ndarray, np.ndarray]:
    """Per scene: the episode's ``key`` and 1 (0, 0 for a scene without an episode)."""
    pos = {s: k for k, s in enumerate(scenes)}
    num, den = np.zeros(len(scenes)), np.zeros(len(scenes))
    for e in episodes:
        k = pos[e["scene"]]
        num[k], den[k] = float(e[key]), 1.0
    return num, den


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
    failed attempts per episode and the items left; against the first scorer with the same
    estimator, win/tie/loss and the paired difference over the scenes (clutter: episodes) where
    both define the statistic. Depends only on the records (not on workers or resume)."""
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
                block["vs_first"] = {
                    "against": scorers[0],
                    **_win_tie_loss(mine, ref, scenes, resamples=resamples, seed=seed),
                }
                if mode == "clutter":  # per episode: the episodes share the initial bin
                    first = [e for e in episodes if e["scorer"] == scorers[0]]
                    for name, tol in EPISODE_TIE_TOL.items():
                        a = _episode_arrays(eps, scenes, name)
                        b = _episode_arrays(
                            [e for e in first if e["estimator"] == est], scenes, name
                        )
                        d, wtl = _paired(name, tol, a, b, resamples, seed)
                        block["vs_first"]["difference"][name] = d
                        block["vs_first"][name] = wtl
            configs.append(block)
    return {
        "format": "gentlegrasp.evaluate.summary/2",
        "mode": mode,
        "scenes": len(scenes),
        "attempts": len(records),
        "bootstrap": {
            "resamples": resamples,
            "seed": seed,
            "level": 0.95,
            "over": "scenes",
            "paired_over": "scenes where both configurations define the statistic",
        },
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
#: (statistic, column, format) of the overall table.
_COLUMNS = [
    ("grasp_rate", "grasp rate", ".0%"),
    ("mean_of_stiffness", "mean of stiffness, all grasps", ".4f"),
    ("mean_of_stiffness_held", "mean of stiffness, held grasps", ".4f"),
    ("deformation_rate_pct", "deformation %", ".2f"),
    ("closure_mm", "closure mm", ".2f"),
    ("slip_rate", "slip", ".0%"),
    ("success_rate", "success", ".0%"),
]
_NAMES = {k: name for k, name, _ in _COLUMNS} | {"failed_attempts": "failed attempts"}
#: Statistics with a per-item table.
_PER_ITEM = ("mean_of_stiffness", "mean_of_stiffness_held", "deformation_rate_pct", "closure_mm")
#: Format of a paired difference (success: percentage points).
_DIFF_SPEC = {
    "mean_of_stiffness": "+.4f",
    "mean_of_stiffness_held": "+.4f",
    "deformation_rate_pct": "+.2f",
    "closure_mm": "+.2f",
    "success_rate": "+.0%",
    "failed_attempts": "+.2f",
}


def _paired_keys(vs: list[dict[str, Any]]) -> list[str]:
    """The paired statistics the configs ``vs`` carry, in table order (clutter adds
    ``failed_attempts``)."""
    return [k for k in (*TIE_TOL, *EPISODE_TIE_TOL) if any(k in c["vs_first"] for c in vs)]


def _fmt(e: dict[str, Any] | None, spec: str, *, n: bool = True, sep: str = " ") -> str:
    """``value [lo, hi] (n N)``; ``n/a`` without a value, ``no interval`` without one."""
    if not e:
        return "n/a"
    if e["value"] is None:
        text = "n/a"
    elif e["lo"] is None:
        text = f"{format(e['value'], spec)}, no interval"
    else:
        text = f"{format(e['value'], spec)} [{format(e['lo'], spec)}, {format(e['hi'], spec)}]"
    return f"{text}{sep}(n {e['n']})" if n else text


def _row(cells: list[str]) -> str:
    return "| " + " | ".join(cells) + " |"


def summary_markdown(summary: dict[str, Any], *, title: str = "") -> str:
    """Markdown tables: overall per config, clutter episodes, per item, and against the first
    scorer win/tie/loss and the paired difference (every value with its ``n``)."""
    lines = [f"# {title or 'gentlegrasp evaluate grasps'}", ""]
    lines.append(
        f"{summary['mode']} mode, {summary['scenes']} scene(s), {summary['attempts']} attempt(s); "
        "values with bootstrap 95 % intervals over scenes "
        f"({summary['bootstrap']['resamples']} resamples) and the number of attempts each is "
        "over (n); paired comparisons are over the scenes both configurations define (n)."
    )
    lines.append("")
    lines.append("## Overall")
    lines.append("")
    head = ["scorer", "estimator", "attempts"] + [c[1] for c in _COLUMNS]
    lines += [_row(head), "|" + "---|" * len(head)]
    for c in summary["configs"]:
        o = c["overall"]
        row = [config_label(c, "scorer"), config_label(c, "estimator"), str(o["attempts"])]
        row += [_fmt(o.get(k), s) for k, _, s in _COLUMNS]
        lines.append(_row(row))
    if any(c.get("oracle") for c in summary["configs"]):
        lines += ["", "(oracle): the stage was handed the simulator's ground truth."]
    if summary["mode"] == "clutter":
        lines += ["", "## Clutter episodes", ""]
        head = ["scorer", "estimator", "episodes", "attempts per item", "failed attempts",
                "picked", "fell out", "left in bin", "at cap"]  # fmt: skip
        lines += [_row(head), "|" + "---|" * len(head)]
        for c in summary["configs"]:
            k = c["clutter"]
            lines.append(
                _row(
                    [
                        config_label(c, "scorer"),
                        config_label(c, "estimator"),
                        str(k["episodes"]),
                        _fmt(k["attempts_per_item"], ".2f", n=False),
                        _fmt(k["failed_attempts"], ".2f", n=False),
                        str(k["items_picked"]),
                        str(k["items_fell_out"]),
                        str(k["items_left"]),
                        str(k["episodes_at_cap"]),
                    ]  # fmt: skip
                )
            )
        for c in summary["configs"]:
            for scene, names in c["clutter"]["left"].items():
                lines.append(
                    f"- {config_label(c, 'scorer')}/{config_label(c, 'estimator')}, scene {scene}: "
                    f"left {', '.join(names)}"
                )
    items = sorted({it for c in summary["configs"] for it in c["per_item"]})
    specs = {k: s for k, _, s in _COLUMNS}
    for key in _PER_ITEM:
        lines += ["", f"## Per item: {_NAMES[key]}", ""]
        labels = [
            f"{config_label(c, 'scorer')}/{config_label(c, 'estimator')}"
            for c in summary["configs"]
        ]
        lines += ["| item | " + " | ".join(labels) + " |", "|---|" + "---|" * len(labels)]
        for it in items:
            cells = [
                _fmt(c["per_item"].get(it, {}).get(key), specs[key]) for c in summary["configs"]
            ]
            lines.append(f"| {it} | " + " | ".join(cells) + " |")
    vs = [c for c in summary["configs"] if "vs_first" in c]
    if vs:
        lines += ["", "## Paired per scene against the first scorer (win / tie / loss)", ""]
        keys = _paired_keys(vs)
        head = ["scorer", "estimator", "against"] + [_NAMES[k] for k in keys]
        lines += [_row(head), "|" + "---|" * len(head)]
        for c in vs:
            v = c["vs_first"]
            cells = [
                f"{v[k]['win']} / {v[k]['tie']} / {v[k]['loss']}" if k in v else "n/a" for k in keys
            ]
            who = [config_label(c, "scorer"), config_label(c, "estimator"), v["against"]]
            lines.append(_row([*who, *cells]))
        lines += [
            "",
            "## Paired difference against the first scorer (this - first over the n scenes "
            "both define, 95 % interval over those scenes)",
            "",
        ]
        lines += [_row(head), "|" + "---|" * len(head)]
        for c in vs:
            v = c["vs_first"]
            cells = [_fmt(v["difference"].get(k), _DIFF_SPEC[k]) for k in keys]
            who = [config_label(c, "scorer"), config_label(c, "estimator"), v["against"]]
            lines.append(_row([*who, *cells]))
    return "\n".join(lines) + "\n"


def console_tables(summary: dict[str, Any]) -> list[Any]:
    """The overall table and, with several scorers, the paired one, as ``rich`` tables (what
    ``evaluate grasps`` prints): every value with its interval and, below it, its n."""
    from rich.table import Table

    t = Table(
        title=f"{summary['mode']}: {summary['scenes']} scene(s), {summary['attempts']} attempt(s)"
    )
    t.add_column("scorer")
    t.add_column("estimator")
    # the closure in mm does not fit the 160 columns beside long labels: it is in the paired
    # table below, and in summary.md / .json / .csv
    columns = [col for col in _COLUMNS if col[0] != "closure_mm"]
    for _, name, _ in columns:
        t.add_column(name, justify="right")
    for c in summary["configs"]:
        o = c["overall"]
        # three decimals for the mean of stiffness on the console (summary.md: four)
        cells = [_fmt(o.get(k), s.replace(".4f", ".3f"), sep="\n") for k, _, s in columns]
        t.add_row(config_label(c, "scorer"), config_label(c, "estimator"), *cells)
    out = [t]
    vs = [c for c in summary["configs"] if "vs_first" in c]
    if vs:
        p = Table(
            title="paired against the first scorer: this - first over the n scenes both "
            "define; win / tie / loss on those scenes"
        )
        for col in ("scorer", "estimator", "against"):
            p.add_column(col)
        keys = _paired_keys(vs)
        for k in keys:
            p.add_column(_NAMES[k], justify="right")
        for c in vs:
            v = c["vs_first"]
            cells = [
                _fmt(v["difference"].get(k), _DIFF_SPEC[k], n=False)
                + f"\nn {v['difference'][k]['n']}: {v[k]['win']} / {v[k]['tie']} / {v[k]['loss']}"
                if k in v
                else "n/a"
                for k in keys
            ]
            p.add_row(config_label(c, "scorer"), config_label(c, "estimator"), v["against"], *cells)
        out.append(p)
    return out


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
