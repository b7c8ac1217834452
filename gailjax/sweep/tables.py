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

from gailjax.errors import GailjaxError
from gailjax.sweep.grid import ALGORITHMS, ENV_NAMES, OPTION_NAMES

PAPER_COLUMNS = {
    "A": "environment",
    "B": "depth",
    "C": "own_generator_trajectories",
    "D": "access_to_expert",
    "E": "sample_with_cost",
    "F": "discriminate_with_cost",
    "G": "final expert pairs",
    "H": "expert reward (training trajectory)",
    "I": "expert std (training trajectory)",
    "J": "BC reward",
    "K": "BC std",
    "L": "GAIL reward",
    "M": "GAIL std",
    "N": "BC fidelity",
    "O": "GAIL fidelity",
}


# what the tables read of a row: its config's fields, and its metrics (with their parts)
ROW_CONFIG = ("algorithm", "env", "depth", "run", "options")
ROW_METRICS = {
    "reward": ("mean", "std"),
    "expert_reward": ("mean", "std"),
    "training_expert_reward": ("mean", "std"),
    "fidelity_expert_states": (),
    "n_expert_pairs": (),
    "selection_reward": (),
}


def check_rows(numbered_rows, path) -> list[dict]:
    """The rows of ``numbered_rows`` (``(line number, row)``, as
    :meth:`~gailjax.sweep.Store.numbered_rows` gives them) if each has what the tables read; the
    first that does not is an error naming the file, the line and what is missing."""
    for number, row in numbered_rows:
        config, metrics = row.get("config"), row.get("metrics")
        missing = None
        if not isinstance(config, dict):
            missing = "'config'"
        elif [k for k in ROW_CONFIG if k not in config]:
            missing = f"config {[k for k in ROW_CONFIG if k not in config]}"
        elif not isinstance(config["options"], dict) or set(OPTION_NAMES) - set(config["options"]):
            missing = f"config options {list(OPTION_NAMES)}"
        elif config["env"] not in ENV_NAMES or config["algorithm"] not in ALGORITHMS:
            # they name the tables' files and fill their cells: only the grid's own values
            given = repr((config["env"], config["algorithm"]))[:80]
            missing = f"env of {list(ENV_NAMES)} and algorithm of {list(ALGORITHMS)} ({given})"
        elif not isinstance(metrics, dict):
            missing = "'metrics'"
        else:
            for name, parts in ROW_METRICS.items():
                value = metrics.get(name, KeyError)
                whole = not parts or (isinstance(value, dict) and all(p in value for p in parts))
                if value is KeyError or not whole:
                    missing = f"metrics {name!r}" + (f" with {list(parts)}" if parts else "")
                    break
        if missing:
            raise GailjaxError(
                f"{path}:{number}: row {row['key']!r} has no {missing}, which every row a sweep "
                "writes has; the tables cannot read it: remove or repair that line"
            )
    return [row for _, row in numbered_rows]


def mean_ci95(values) -> tuple[float, float]:
    """``(mean, half-width of the 95% t-interval)`` of ``values``."""
    x = np.asarray(list(values), dtype=np.float64)
    if x.size == 0:
        raise GailjaxError("values: no values to summarise")
    if x.size == 1:
        return float(x[0]), math.nan
    half = scipy_stats.t.ppf(0.975, x.size - 1) * x.std(ddof=1) / math.sqrt(x.size)
    return float(x.mean()), float(half)


def paper_table(rows: list[dict], env: str) -> list[dict]:
    """One row per GAIL run of ``env`` in the layout of the paper's Tables 8-10 (A-O).

    H and I are, as in the paper, the return of the run's training expert trajectory (its mean
    and std over the ``n_expert_episodes`` episodes: std 0 for the paper's one); the expert's
    return over evaluation episodes is in :func:`comparison_table`. BC columns (J, K, N)
    average the BC baselines of the same env, depth and run, which train on the same expert
    trajectory as the GAIL run. Rewards are over each tree's evaluation episodes, fidelity on
    the shared expert test set. Sorted by GAIL reward (L), then GAIL fidelity (O), both
    descending: a listing of every run, not a choice of one.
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

        def mean(get, baselines=baselines):
            return float(np.mean([get(b) for b in baselines])) if baselines else math.nan

        table.append(
            {
                "A": env,
                "B": c["depth"],
                **{
                    col: bool(c["options"][name])
                    for col, name in zip("CDEF", OPTION_NAMES, strict=True)
                },
                "G": m["n_expert_pairs"],
                "H": m["training_expert_reward"]["mean"],
                "I": m["training_expert_reward"]["std"],
                "J": mean(lambda b: b["reward"]["mean"]),
                "K": mean(lambda b: b["reward"]["std"]),
                "L": m["reward"]["mean"],
                "M": m["reward"]["std"],
                "N": mean(lambda b: b["fidelity_expert_states"]),
                "O": m["fidelity_expert_states"],
            }
        )
    table.sort(key=lambda row: (-row["L"], -row["O"]))
    return table


ALGORITHM_ORDER = ("expert", "bc", "gail", "dagger", "viper", "aggrevate")


def comparison_table(rows: list[dict]) -> list[dict]:
    """The paper's Tables 4-6 on ONE expert: per environment and depth, the expert, BC, GAIL,
    DAgger, VIPER and AggreVaTe, each as mean and 95% interval over runs (seeds).

    GAIL's row is one option combination per depth, chosen on the SELECTION episodes: the
    highest mean over runs of the selection return of each run's chosen tree (ties to the
    combination listed first), while the row reports that combination's EVALUATION episodes
    and test-set fidelity, which the choice never saw (``chosen_by``). It is named in the
    ``options`` column as four 0/1 flags (own, access, sample, discriminate); GAIL with all
    four options is a row of its own. Every combination is in :func:`paper_table`. The expert
    row is the expert's return over the runs' evaluation episodes. ``std`` is the mean
    within-run standard deviation of the return.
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
        # one per set of evaluation episodes (runs that share them share the expert's return)
        expert_evaluations = {
            (m["expert_reward"]["mean"], m["expert_reward"]["std"]) for m in experts
        }
        entries["expert"] = _entry(
            env,
            depth,
            "expert",
            "",
            [{"reward": {"mean": r, "std": sd}} for r, sd in sorted(expert_evaluations)],
        )
        for algorithm in ALGORITHM_ORDER[1:]:
            candidates = {k[3]: ms for k, ms in groups.items() if k[:3] == (env, depth, algorithm)}
            if not candidates:
                continue
            if algorithm == "gail":
                best = choose_on_selection(candidates)
                entries["gail"] = _entry(
                    env,
                    depth,
                    "gail (options chosen on selection episodes)",
                    best,
                    candidates[best],
                    chosen_by="selection episodes",
                )
                if "1111" in candidates and best != "1111":
                    entries["gail all"] = _entry(
                        env, depth, "gail (all options)", "1111", candidates["1111"]
                    )
            else:
                (only,) = candidates.values()
                entries[algorithm] = _entry(env, depth, algorithm, "", only)
        out += list(entries.values())
    return out


def choose_on_selection(candidates: dict[str, list[dict]]) -> str:
    """The option combination whose runs' chosen trees have the highest mean selection return
    (each run's ``selection_reward``: measured on its selection episodes, independent of the
    evaluation episodes and test set that are reported); ties to the first in sorted order."""
    missing = [o for o, ms in candidates.items() if any(m["selection_reward"] is None for m in ms)]
    if missing:
        raise GailjaxError(f"rows: GAIL runs with options {missing[0]} carry no selection_reward")
    return max(
        sorted(candidates),
        key=lambda o: np.mean([m["selection_reward"] for m in candidates[o]]),
    )


def _entry(env, depth, algorithm, options, metrics, chosen_by="") -> dict:
    reward, reward_ci = mean_ci95([m["reward"]["mean"] for m in metrics])
    has_fidelity = all("fidelity_expert_states" in m for m in metrics)
    fidelity, fidelity_ci = (
        mean_ci95([m["fidelity_expert_states"] for m in metrics])
        if has_fidelity
        else (math.nan, math.nan)
    )
    std = [m["reward"]["std"] for m in metrics]
    return {
        "env": env,
        "depth": depth,
        "algorithm": algorithm,
        "options": options,
        "chosen_by": chosen_by,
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
