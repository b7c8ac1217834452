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


ALGORITHM_ORDER = ("expert", "bc", "gail", "dagger", "viper", "aggrevate")


def comparison_table(rows: list[dict]) -> list[dict]:
    """The paper's Tables 4-6 on ONE expert: per environment and depth, the expert, BC, GAIL,
    DAgger, VIPER and AggreVaTe, each as mean and 95% interval over runs (seeds).

    GAIL is the option combination with the highest mean reward over runs at that depth (as
    the paper reports its best GAIL tree; ties go to the higher mean fidelity), named in the
    ``options`` column as four 0/1 flags (own, access, sample, discriminate), with GAIL with
    all four options as a row of its own. The expert row is the expert's own return over the
    runs' evaluation seeds. ``std`` is the mean within-run standard deviation of the return.
    """
    groups: dict[tuple, list[dict]] = defaultdict(list)
    for r in rows:
        c = r["config"]
        flags = "".join("1" if c["options"][name] else "0" for name in OPTION_NAMES)
        label = flags if c["algorithm"] == "gail" else ""
        groups[(c["env"], c["depth"], c["algorithm"], label)].append(r["metrics"])
    out = []
    for env, depth in sorted({(k[0], k[1]) for k in groups}):
        entries = {}
        experts = [m for k, ms in groups.items() if k[:2] == (env, depth) for m in ms]
        expert_evaluations = {
            (m["expert_reward_mean"], m.get("expert_reward_std", math.nan)) for m in experts
        }
        entries["expert"] = _entry(
            env,
            depth,
            "expert",
            "",
            [{"reward_mean": r, "reward_std": sd} for r, sd in sorted(expert_evaluations)],
        )
        for algorithm in ALGORITHM_ORDER[1:]:
            candidates = {k[3]: ms for k, ms in groups.items() if k[:3] == (env, depth, algorithm)}
            if not candidates:
                continue
            if algorithm == "gail":
                best = max(
                    candidates,
                    key=lambda o: (
                        np.mean([m["reward_mean"] for m in candidates[o]]),
                        np.mean([m["fidelity"] for m in candidates[o]]),
                    ),
                )
                entries["gail"] = _entry(env, depth, "gail (best options)", best, candidates[best])
                if "1111" in candidates and best != "1111":
                    entries["gail all"] = _entry(
                        env, depth, "gail (all options)", "1111", candidates["1111"]
                    )
            else:
                (only,) = candidates.values()
                entries[algorithm] = _entry(env, depth, algorithm, "", only)
        out += list(entries.values())
    return out


def _entry(env, depth, algorithm, options, metrics) -> dict:
    reward, reward_ci = mean_ci95([m["reward_mean"] for m in metrics])
    has_fidelity = all("fidelity" in m for m in metrics)
    fidelity, fidelity_ci = (
        mean_ci95([m["fidelity"] for m in metrics]) if has_fidelity else (math.nan, math.nan)
    )
    std = [m["reward_std"] for m in metrics if "reward_std" in m]
    return {
        "env": env,
        "depth": depth,
        "algorithm": algorithm,
        "options": options,
        "n": len(metrics),
        "reward": reward,
        "reward_ci95": reward_ci,
        "std": float(np.mean(std)) if std else math.nan,
        "fidelity": fidelity,
        "fidelity_ci95": fidelity_ci,
    }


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
