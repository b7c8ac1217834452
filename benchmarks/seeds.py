"""Quality numbers over seeds, and paired comparisons between extractors.

One seed is no ranking: a tree fitted on ten episodes can score 112 with one seed and 500 with
the next. The quality benchmarks run every configuration for several seeds and report, per
row, the median across seeds with the 95% t-interval of the mean across seeds (each seed's
number is its tree's mean return over the evaluation episodes of that seed); the per-seed
values stay in the JSON.

A comparison of two extractors is paired: the same seed gives both the same expert data
(the training stream) and the same evaluation episodes (the evaluation stream), so the
per-seed differences carry the comparison, and their mean with its 95% t-interval is what a
claim "A beats B" rests on (an interval that holds 0 is no claim).
"""

from __future__ import annotations

import math

import numpy as np
from scipy import stats as scipy_stats


def t_half_width(values) -> float:
    """Half-width of the 95% t-interval of the mean of ``values`` (NaN for one value)."""
    x = np.asarray(values, dtype=np.float64)
    if x.size < 2:
        return math.nan
    return float(scipy_stats.t.ppf(0.975, x.size - 1) * x.std(ddof=1) / math.sqrt(x.size))


def summary(values) -> dict:
    """Median, mean with its 95% t-interval, range and the per-seed values."""
    x = np.asarray(values, dtype=np.float64)
    if x.size == 0:
        raise ValueError("summary: no values")
    return {
        "median": float(np.median(x)),
        "mean": float(x.mean()),
        "ci95": t_half_width(x),
        "min": float(x.min()),
        "max": float(x.max()),
        "n_seeds": int(x.size),
        "per_seed": [float(v) for v in x],
    }


def paired(a, b) -> dict:
    """``a - b`` seed by seed (same seeds, same data, same evaluation episodes): the mean
    difference with its 95% t-interval, the median difference and the seeds where a wins."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if a.shape != b.shape or a.size == 0:
        raise ValueError("paired: two equally long, non-empty lists of per-seed values")
    d = a - b
    half = t_half_width(d)
    return {
        "mean_difference": float(d.mean()),
        "ci95": half,
        "median_difference": float(np.median(d)),
        "wins": int((d > 0).sum()),
        "ties": int((d == 0).sum()),
        "n_seeds": int(d.size),
        "per_seed": [float(v) for v in d],
        "verdict": verdict(float(d.mean()), half),
    }


def verdict(mean: float, half: float) -> str:
    """What a paired difference supports: a claim only when its interval excludes 0."""
    if math.isnan(half):
        return "one seed: no claim"
    if mean - half > 0:
        return "higher"
    if mean + half < 0:
        return "lower"
    return "no difference shown"


def cell(s: dict, fmt: str = ".1f") -> str:
    """``median (mean ± ci)`` for a table cell."""
    ci = "" if math.isnan(s["ci95"]) else f" ± {s['ci95']:{fmt}}"
    return f"{s['median']:{fmt}} (mean {s['mean']:{fmt}}{ci})"


def seed_list(text: str) -> list[int]:
    """``--seeds``: a count N (seeds 0..N-1) or a comma-separated list."""
    if "," in text:
        return [int(s) for s in text.split(",")]
    n = int(text)
    if n < 1:
        raise SystemExit("--seeds: a count >= 1 or a comma-separated list of seeds")
    return list(range(n))
