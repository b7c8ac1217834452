"""The paper's tables from a store's rows: Tables 8-10 (columns A-O), and the comparison of
extractors on the same expert as mean with a 95% interval over seeds.

Interval: for values ``x_1..x_n`` the mean ``m`` and ``m +- t_{0.975, n-1} * s / sqrt(n)`` with
``s`` the sample standard deviation (``ddof=1``); with one value the half-width is NaN.
"""

from __future__ import annotations

import csv
import io
import math
from collections import defaultdict

import numpy as np
from scipy import stats as scipy_stats

from gailjax.sweep.grid import OPTION_NAMES

PAPER_COLUMNS = {
    "A": "environment",
    "B": "depth",
    "C": "own_generator_trajectories",
    "D": "access_to_expert",
    "E": "sample_with_cost",
    "F": "discriminate_with_cost",
    "G": "final expert pairs",
    "H": "expert reward",
    "I": "expert std",
    "J": "BC reward",
    "K": "BC std",
    "L": "GAIL reward",
    "M": "GAIL std",
    "N": "BC fidelity",
    "O": "GAIL fidelity",
}


def mean_ci95(values) -> tuple[float, float]:
    """``(mean, half-width of the 95% t-interval)`` of ``values``."""
    x = np.asarray(list(values), dtype=np.float64)
    if x.size == 0:
        raise ValueError("values: no values to summarise")
    if x.size == 1:
        return float(x[0]), math.nan
    half = scipy_stats.t.ppf(0.975, x.size - 1) * x.std(ddof=1) / math.sqrt(x.size)
    return float(x.mean()), float(half)


def paper_table(rows: list[dict], env: str) -> list[dict]:
    """One row per GAIL run of ``env`` in the layout of the paper's Tables 8-10 (A-O).

    BC columns (J, K, N) average the BC baselines of the same env, depth and run. Sorted by GAIL
    reward (L), then GAIL fidelity (O), both descending.
    """
    bc = defaultdict(list)
    for r in rows:
        if r["config"]["algorithm"] == "bc" and r["config"]["env"] == env:
            bc[(r["config"]["depth"], r["config"]["run"])].append(r["metrics"])
    table = []
    for r in rows:
        c, m = r["config"], r["metrics"]
        if c["algorithm"] != "gail" or c["env"] != env:
            continue
        baselines = bc.get((c["depth"], c["run"]), [])

        def mean(k, baselines=baselines):
            return float(np.mean([b[k] for b in baselines])) if baselines else math.nan

        table.append(
            {
                "A": env,
                "B": c["depth"],
                **{
                    col: bool(c["options"][name])
                    for col, name in zip("CDEF", OPTION_NAMES, strict=True)
                },
                "G": m["n_expert_pairs"],
                "H": m["expert_reward_mean"],
                "I": m["expert_reward_std"],
                "J": mean("reward_mean"),
                "K": mean("reward_std"),
                "L": m["reward_mean"],
                "M": m["reward_std"],
                "N": mean("fidelity"),
                "O": m["fidelity"],
            }
        )
    table.sort(key=lambda row: (-row["L"], -row["O"]))
    return table


def comparison_table(rows: list[dict], metric: str = "reward_mean") -> list[dict]:
    """Per environment and algorithm: ``metric`` as mean and 95% interval over runs."""
    groups = defaultdict(list)
    for r in rows:
        groups[(r["config"]["env"], r["config"]["algorithm"])].append(r["metrics"][metric])
    out = []
    for (env, algorithm), values in sorted(groups.items()):
        mean, half = mean_ci95(values)
        out.append(
            {"env": env, "algorithm": algorithm, "n": len(values), "mean": mean, "ci95": half}
        )
    return out


def to_markdown(table: list[dict]) -> str:
    if not table:
        return "(no rows)\n"
    header = list(table[0])
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for row in table:
        lines.append("| " + " | ".join(_fmt(row[h]) for h in header) + " |")
    return "\n".join(lines) + "\n"


def to_csv(table: list[dict]) -> str:
    buf = io.StringIO()
    if table:
        writer = csv.DictWriter(buf, fieldnames=list(table[0]))
        writer.writeheader()
        writer.writerows(table)
    return buf.getvalue()


def _fmt(value) -> str:
    if isinstance(value, bool):
        return "TRUE" if value else "FALSE"
    if isinstance(value, float):
        return "nan" if math.isnan(value) else f"{value:.4g}"
    return str(value)
