"""Tree quality on the zoo experts: every extractor x {plain, refined} x depth, with Pareto
tables of return vs fidelity vs leaves. Not asserted.

For each environment, algorithm, depth and seed (``--seeds``, default 5): extract a tree,
refine it with ``gailjax.refine`` (ES on the seed's training stream, the choice on its selection
stream), and evaluate the plain and the refined tree on the SAME ``--episodes`` evaluation
episodes of the seed's evaluation stream, with fidelity on one shared expert test set of
``--test-episodes`` episodes (the test-set stream of seed 0) and on the tree's own states.
Wall time per run: the extraction's (plain), extraction plus refinement's (refined).

A row is one configuration over the seeds (benchmarks/seeds.py): the median across seeds with
the 95% t-interval of the mean across seeds, each seed's number being its tree's mean return
over the evaluation episodes; the per-seed runs stay in the JSON (``runs``). Each run also
carries its selection score: the tree's mean return on the seed's selection episodes (the
original's and the refined's, as ``refine`` measured them to choose). The target lines pick,
among the rows a target allows, the row with the best SELECTION score (its median over seeds),
and report its EVALUATION numbers: no row is chosen on the numbers it reports.

    python benchmarks/quality.py                      # bc, dagger, viper; depths 1-3; 5 seeds
    python benchmarks/quality.py --quick              # smoke test: CartPole, bc, depth 1, 2 seeds
    python benchmarks/quality.py --targets            # the rows the targets allow (bc, dagger)
    python benchmarks/quality.py --algorithms bc,dagger,viper,gail --envs Acrobot-v1
    python benchmarks/quality.py --tables-from axis.json oblique.json   # two runs' rows together
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import jax
import numpy as np
import record  # benchmarks/: results as data
import render_results
import seeds

from gailjax import envs, protocol, refinement, trees
from gailjax.algorithms import GAILConfig, behavioural_cloning, dagger, gail, viper
from gailjax.experts import zoo
from gailjax.sweep.tables import mean_ci95

DEFAULT_OUT = Path(__file__).resolve().parent / "results" / "quality.json"
PRUNING: dict = {}  # --ccp-alpha: the pruning of every fit (default: each config's own)
ALGORITHMS = {
    "bc": lambda env, e, d, s, split: behavioural_cloning(
        env, e, depth=d, n_expert_episodes=10, seed=s, split=split, **PRUNING
    ),
    "dagger": lambda env, e, d, s, split: dagger(env, e, depth=d, seed=s, split=split, **PRUNING),
    "viper": lambda env, e, d, s, split: viper(env, e, depth=d, seed=s, split=split, **PRUNING),
    "gail": lambda env, e, d, s, split: gail(
        env,
        e,
        GAILConfig(
            depth=d,
            own_generator_trajectories=True,
            access_to_expert=True,
            sample_with_cost=True,
            discriminate_with_cost=True,
            split=split,
            **PRUNING,
        ),
        seed=s,
    ),
}
# (env, which rows may meet it, the target return, the rows it allows): the issues' targets. A
# target "within F%" is relative to the expert: within F% of its return.
TARGETS = [
    ("CartPole-v1", "depth <= 2", 500.0, lambda r: r["depth"] <= 2),
    ("CartPole-v1", "depth 1, oblique", 500.0, lambda r: r["depth"] == 1 and r["split"] != "axis"),
    ("MountainCar-v0", "depth <= 2", -101.0, lambda r: r["depth"] <= 2),
    ("Acrobot-v1", "depth <= 3", -80.0, lambda r: r["depth"] <= 3),
    (
        "Pendulum-v1",
        "depth <= 3, within 10% of the expert",
        "within 10%",
        lambda r: r["depth"] <= 3,
    ),
    (
        "LunarLander-v3",
        "depth <= 2, oblique",
        200.0,
        lambda r: r["depth"] <= 2 and r["split"] != "axis",
    ),
    (
        "LunarLander-v3",
        "depth <= 3, axis",
        200.0,
        lambda r: r["depth"] <= 3 and r["split"] == "axis",
    ),
]


# --targets: the depth each target allows, the one row per environment it runs
TARGET_DEPTHS = {"CartPole-v1": [2], "MountainCar-v0": [2], "Acrobot-v1": [3], "Pendulum-v1": [3]}


def target_return(target, expert: float) -> float:
    """The return a target asks for: a fixed return, or ("within 10%") within that fraction of
    the expert's return."""
    if isinstance(target, str):
        fraction = float(target.removeprefix("within ").removesuffix("%")) / 100
        return expert - fraction * abs(expert)
    return float(target)


def pareto(rows: list[dict]) -> list[dict]:
    """The rows no other row beats on all of return (higher), fidelity (higher) and leaves
    (fewer) while being strictly better on one: medians over seeds."""

    def key(r):
        return (
            r["return"]["median"],
            r["fidelity_expert_states"]["median"],
            -r["n_leaves"]["median"],
        )

    def dominates(a, b):
        ka, kb = key(a), key(b)
        return all(x >= y for x, y in zip(ka, kb, strict=True)) and ka != kb

    front = [r for r in rows if not any(dominates(o, r) for o in rows)]
    return sorted(front, key=lambda r: (-key(r)[0], -key(r)[1]))


def row_of(env, algo, split, depth, seed, refined, record, n_leaves, seconds, selection, extra):
    mean, ci = mean_ci95(record.reward.returns)
    return {
        "env": env,
        "algorithm": algo,
        "split": split,
        "refined": refined,
        "depth": depth,
        "seed": seed,
        "return_mean": mean,
        "return_ci95": ci,
        "return_std": record.reward.std,
        "return_min": record.reward.min,
        "n_episodes": record.reward.n_episodes,
        "fidelity_expert_states": record.fidelity_expert_states,
        "fidelity_own_states": record.fidelity_own_states,
        "n_leaves": n_leaves,
        "seconds": seconds,
        "selection_return": selection,
        "expert_return": record.expert_reward.mean,
        **extra,
    }


CONFIG = ("env", "algorithm", "split", "refined", "depth")  # what makes a row; seeds vary
OVER_SEEDS = (
    "return_mean",
    "return_min",
    "fidelity_expert_states",
    "fidelity_own_states",
    "n_leaves",
    "seconds",
    "selection_return",
    "expert_return",
)


def summarise(runs: list[dict]) -> list[dict]:
    """One row per configuration: each figure over its seeds (median, 95% t-interval, the
    per-seed values); ``return`` is the per-seed evaluation means' summary."""
    groups: dict[tuple, list[dict]] = {}
    for r in runs:
        groups.setdefault(tuple(r[k] for k in CONFIG), []).append(r)
    rows = []
    for config, group in groups.items():
        row = dict(zip(CONFIG, config, strict=True))
        row["seeds"] = [r["seed"] for r in group]
        for field in OVER_SEEDS:
            name = "return" if field == "return_mean" else field
            row[name] = seeds.summary([r[field] for r in group])
        rows.append(row)
    return rows


def _label(r: dict) -> str:
    refined = "refined" if r["refined"] else "plain"
    return f"{r['algorithm']} {r['split']} depth {r['depth']} {refined}"


def targets(rows: list[dict]) -> list[dict]:
    """Per target: among the rows it allows, the one with the best median SELECTION return,
    reported by its EVALUATION numbers."""
    out = []
    for env, allowed, wanted, ok in TARGETS:
        candidates = [r for r in rows if r["env"] == env and ok(r)]
        if not candidates:
            continue
        best = max(candidates, key=lambda r: r["selection_return"]["median"])
        target = target_return(wanted, best["expert_return"]["median"])
        out.append(
            {
                "env": env,
                "allowed": allowed,
                "target": target,
                "selected": _label(best),
                "selection_return": best["selection_return"]["median"],
                "return": best["return"],
                "fidelity_expert_states": best["fidelity_expert_states"]["median"],
                "met": best["return"]["median"] >= target,
                "rows_at_or_above": sum(r["return"]["median"] >= target for r in candidates),
                "rows_allowed": len(candidates),
            }
        )
    return out


def rows_table(rows: list[dict], episodes) -> dict:
    front = {
        id(r)
        for name in dict.fromkeys(r["env"] for r in rows)
        for r in pareto([r for r in rows if r["env"] == name])
    }
    n = sorted({r["return"]["n_seeds"] for r in rows}) or [0]
    return record.table(
        f"Every configuration: median over {'/'.join(map(str, n))} seeds (mean ± 95% "
        f"t-interval across seeds); each seed's return is over {episodes} evaluation episodes "
        "of its own evaluation stream",
        [
            "env",
            "algorithm",
            "split",
            "refined",
            "depth",
            "leaves",
            "return",
            "seed range",
            "worst episode",
            "fidelity",
            "own-state fidelity",
            "selection return",
            "wall s",
            "Pareto",
        ],
        [
            [
                r["env"],
                r["algorithm"],
                r["split"],
                "refined" if r["refined"] else "plain",
                r["depth"],
                f"{r['n_leaves']['median']:g}",
                seeds.cell(r["return"], ".2f"),
                f"{r['return']['min']:.2f} .. {r['return']['max']:.2f}",
                f"{r['return_min']['min']:g}",
                f"{r['fidelity_expert_states']['median']:.1%}",
                f"{r['fidelity_own_states']['median']:.1%}",
                f"{r['selection_return']['median']:.2f}",
                f"{r['seconds']['median']:.1f}",
                "yes" if id(r) in front else "",
            ]
            for r in rows
        ],
        note="Pareto: no other row of its environment is at least as good on return, fidelity "
        "and leaves (medians) and better on one.",
    )


def targets_table(chosen: list[dict]) -> dict:
    return record.table(
        "Targets: the row with the best median selection return among those a target allows, "
        "reported by its evaluation return (median over seeds, mean ± 95% t-interval)",
        [
            "env",
            "rows allowed",
            "target",
            "selected",
            "return",
            "fidelity",
            "verdict",
            "rows at or above the target",
        ],
        [
            [
                t["env"],
                t["allowed"],
                f"{t['target']:g}",
                t["selected"],
                seeds.cell(t["return"], ".2f"),
                f"{t['fidelity_expert_states']:.1%}",
                "met" if t["met"] else "NOT met",
                f"{t['rows_at_or_above']} of {t['rows_allowed']}",
            ]
            for t in chosen
        ],
    )


def print_tables(runs: list[dict]) -> list[dict]:
    """All rows (over seeds), the Pareto front per environment, the targets and the
    refinement timings; returns the result's tables (all rows, targets)."""
    rows = summarise(runs)
    episodes = "/".join(sorted({str(r["n_episodes"]) for r in runs}, key=int))
    tables = [rows_table(rows, episodes), targets_table(targets(rows))]
    print()
    print(render_results.markdown_table(tables[0]))
    for name in dict.fromkeys(r["env"] for r in rows):
        front = pareto([r for r in rows if r["env"] == name])
        print(
            f"\nPareto front, {name}: "
            + "; ".join(
                f"{_label(r)} ({r['return']['median']:.2f}, "
                f"{r['fidelity_expert_states']['median']:.1%}, {r['n_leaves']['median']:g} leaves)"
                for r in front
            )
        )
    print()
    print(render_results.markdown_table(tables[1]))
    timed = [r for r in runs if r["refined"] and "refine_seconds_warm" in r]
    for r in timed:
        print(
            f"- refine {r['env']} {r['algorithm']} {r['split']} depth 3 seed {r['seed']}: "
            f"{r['refine_seconds']:.1f} s "
            f"(first call, with compilation), {r['refine_seconds_warm']:.1f} s (again); "
            f"same tree: {r['refine_repeats_bit_for_bit']}"
        )
    return tables


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        description="Every extractor x {plain, refined} x depth on the zoo experts.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    parser.add_argument(
        "--envs",
        default="all",
        help="comma-separated names, 'all' (the discrete ones) and 'continuous'",
    )
    parser.add_argument("--algorithms", default="bc,dagger,viper")
    parser.add_argument("--depths", default="1,2,3")
    parser.add_argument("--splits", default="axis,oblique")
    parser.add_argument(
        "--seeds",
        default=None,
        help="a count N (seeds 0..N-1) or a comma-separated list ('7,' for seed 7 alone); "
        "default 5 (2 with --quick)",
    )
    parser.add_argument("--episodes", type=int, default=500, help="evaluation episodes")
    parser.add_argument("--test-episodes", type=int, default=100, help="fidelity test set")
    parser.add_argument("--population", type=int, default=32)
    parser.add_argument("--generations", type=int, default=40)
    parser.add_argument("--refine-episodes", type=int, default=8, help="per tree per generation")
    parser.add_argument("--leaves", action="store_true", help="also refine the leaf actions")
    parser.add_argument(
        "--ccp-alpha",
        type=float,
        default=None,
        help="cost-complexity pruning of every fit (default: each config's own, 'auto'; the "
        "paper's 0.013 is in squared action units for regression trees, where it prunes most "
        "splits)",
    )
    parser.add_argument(
        "--no-weights", action="store_true", help="oblique rows: refine thresholds only"
    )
    parser.add_argument(
        "--targets",
        action="store_true",
        help="the rows the targets allow, at their depth limits: CartPole-v1 and MountainCar-v0 "
        "at depth 2, Acrobot-v1 and Pendulum-v1 at depth 3 (bc and dagger unless --algorithms)",
    )
    parser.add_argument(
        "--quick",
        action="store_true",
        help="CartPole, bc, depth 1, 50 episodes, 2 seeds (smoke test)",
    )
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT)
    parser.add_argument(
        "--tables-from",
        nargs="+",
        type=Path,
        metavar="JSON",
        help="print the tables of earlier runs' JSON files together (their per-seed runs "
        "concatenated, nothing re-run): e.g. an axis run and an oblique run",
    )
    args = parser.parse_args(argv)
    if args.tables_from:
        runs = []
        for f in args.tables_from:
            data = json.loads(f.read_text())
            runs += data.get("runs", data["rows"])  # before --seeds, a file's rows were runs
        print_tables(runs)
        return 0
    if args.ccp_alpha is not None:
        PRUNING["ccp_alpha"] = args.ccp_alpha
    if args.quick:
        args.envs, args.algorithms, args.depths = "CartPole-v1", "bc", "1"
        args.episodes, args.test_episodes, args.generations = 50, 20, 5
        args.seeds = args.seeds or "2"
    args.seeds = args.seeds or "5"
    seed_values = seeds.seed_list(args.seeds)
    depth_of = {}  # --targets: each environment's own depths
    if args.targets:
        depth_of = TARGET_DEPTHS
        if args.envs == parser.get_default("envs"):  # else: those of the targets' envs named
            args.envs = ",".join(TARGET_DEPTHS)
        elif unknown := [n for n in args.envs.split(",") if n not in TARGET_DEPTHS]:
            parser.error(f"--targets: no target depth for {', '.join(unknown)}")
        if args.algorithms == parser.get_default("algorithms"):
            args.algorithms = "bc,dagger"
    groups = {"all": list(envs.ENV_NAMES), "continuous": list(envs.CONTINUOUS_ENV_NAMES)}
    names = [n for token in args.envs.split(",") for n in groups.get(token, [token])]
    algos = args.algorithms.split(",")
    depths = [int(d) for d in args.depths.split(",")]
    splits = args.splits.split(",")

    runs = []  # one per configuration and seed
    for name in names:
        expert = zoo.zoo_expert(name)
        test_set = protocol.expert_test_set(name, expert, seed=0, n_episodes=args.test_episodes)
        env_depths = depth_of.get(name, depths)
        configs = (
            (a, s, d, k) for a in algos for s in splits for d in env_depths for k in seed_values
        )
        for algo, split, depth, seed in configs:
            started = time.perf_counter()
            ex = ALGORITHMS[algo](name, expert, depth, seed, split)
            extract_s = time.perf_counter() - started
            settings = dict(
                seed=seed,
                population=args.population,
                generations=args.generations,
                episodes=args.refine_episodes,
                leaves=args.leaves,
                weights=split == "oblique" and not args.no_weights,  # two-feature directions
                n_eval_episodes=args.episodes,
                test_set=test_set,
            )
            started = time.perf_counter()
            r = refinement.refine(name, ex, expert, **settings)
            refine_s = time.perf_counter() - started
            extra = {"refine_seconds": refine_s, "extract_seconds": extract_s}
            if depth == 3 and seed == seed_values[0]:  # again: warm timing, and determinism
                started = time.perf_counter()
                again = refinement.refine(name, ex, expert, **settings)
                extra["refine_seconds_warm"] = time.perf_counter() - started
                extra["refine_repeats_bit_for_bit"] = all(
                    np.array_equal(x, y)
                    for x, y in zip(
                        jax.tree.leaves(again.arrays), jax.tree.leaves(r.arrays), strict=True
                    )
                )
            n_leaves = ex.arrays.n_leaves
            spec = envs.make(name)
            extra["rules_plain"] = trees.rules(ex.arrays, spec.feature_names, spec.action_names)
            extra["rules_refined"] = trees.rules(r.arrays, spec.feature_names, spec.action_names)
            runs.append(
                row_of(
                    name, algo, split, depth, seed, False, r.before, n_leaves, extract_s,
                    r.selection_returns["original"], extra,
                )
            )  # fmt: skip
            runs.append(
                row_of(
                    name, algo, split, depth, seed, True, r.after, n_leaves,
                    extract_s + refine_s, r.selection_returns[r.selected],
                    {**extra, "selected": r.selected},
                )
            )  # fmt: skip
            b, a = runs[-2], runs[-1]
            print(
                f"{name:<15} {algo:<7} {split:<8} depth {depth} seed {seed}  plain "
                f"{b['return_mean']:8.2f} "
                f"({b['fidelity_expert_states']:.1%})  refined {a['return_mean']:8.2f} "
                f"({a['fidelity_expert_states']:.1%})  extract {extract_s:.0f} s, refine "
                f"{refine_s:.1f} s",
                flush=True,
            )

    tables = print_tables(runs)
    rows = summarise(runs)
    payload = {
        "args": vars(args) | {"out": str(args.out)},
        "rows": rows,
        "targets": targets(rows),
        "runs": runs,
    }
    record.save(args.out, "quality", payload, tables, argv)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
