"""Tree quality on the zoo experts: every extractor x {plain, refined} x depth, with Pareto
tables of return vs fidelity vs leaves. Not asserted.

For each environment, algorithm and depth (seed ``--seed``): extract a tree, refine it with
``gailjax.refine`` (ES on the seed's training stream, the choice on its selection stream), and
evaluate the plain and the refined tree on the SAME ``--episodes`` evaluation episodes of the
seed's evaluation stream (mean, 95% t-interval), with fidelity on one shared expert test set of
``--test-episodes`` episodes (the test-set stream of seed 0) and on the tree's own states.
Wall time per row: the extraction's (plain), extraction plus refinement's (refined).

Each row also carries its selection score: the tree's mean return on the seed's selection
episodes (the original's and the refined's, as ``refine`` measured them to choose). The target
lines pick, among the rows a target allows, the row with the best SELECTION score, and report
its EVALUATION numbers: no row is chosen on the numbers it reports.

    python benchmarks/quality.py                      # bc, dagger, viper; depths 1-3; 500 episodes
    python benchmarks/quality.py --quick              # smoke test: CartPole, bc, depth 1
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

from gailjax import envs, protocol, refinement, trees
from gailjax.algorithms import GAILConfig, behavioural_cloning, dagger, gail, viper
from gailjax.experts import zoo
from gailjax.provenance import machine_info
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
# (env, which rows may meet it, the target return): the targets
TARGETS = [
    (
        "CartPole-v1",
        "depth <= 2, axis, refined",
        500.0,
        lambda r: r["depth"] <= 2 and r["refined"] and r["split"] == "axis",
    ),
    ("CartPole-v1", "depth 1, oblique", 500.0, lambda r: r["depth"] == 1 and r["split"] != "axis"),
    ("MountainCar-v0", "depth <= 2", -100.0, lambda r: r["depth"] <= 2),
    ("Acrobot-v1", "depth <= 3", -80.0, lambda r: r["depth"] <= 3),
]


def pareto(rows: list[dict]) -> list[dict]:
    """The rows no other row beats on all of return (higher), fidelity (higher) and leaves
    (fewer) while being strictly better on one."""

    def dominates(a, b):
        ge = (
            a["return_mean"] >= b["return_mean"]
            and a["fidelity_expert_states"] >= b["fidelity_expert_states"]
            and a["n_leaves"] <= b["n_leaves"]
        )
        gt = (
            a["return_mean"] > b["return_mean"]
            or a["fidelity_expert_states"] > b["fidelity_expert_states"]
            or a["n_leaves"] < b["n_leaves"]
        )
        return ge and gt

    front = [r for r in rows if not any(dominates(o, r) for o in rows)]
    return sorted(front, key=lambda r: (-r["return_mean"], -r["fidelity_expert_states"]))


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


def print_rows(rows, title):
    print(f"\n{title}\n")
    print(
        "| env | algorithm | split | refined | depth | leaves | return (95% CI) | min | "
        "fidelity | own-state fidelity | selection return | wall s |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['env']} | {r['algorithm']} | {r['split']} | "
            f"{'refined' if r['refined'] else 'plain'} | {r['depth']} | {r['n_leaves']} | "
            f"{r['return_mean']:.2f} ± {r['return_ci95']:.2f} | {r['return_min']:g} | "
            f"{r['fidelity_expert_states']:.1%} | {r['fidelity_own_states']:.1%} | "
            f"{r['selection_return']:.2f} | {r['seconds']:.1f} |"
        )


def print_tables(rows: list[dict]) -> None:
    """All rows, the Pareto front per environment, the targets and the refinement timings."""
    names = list(dict.fromkeys(r["env"] for r in rows))
    print_rows(rows, "All rows")
    for name in names:
        print_rows(pareto([r for r in rows if r["env"] == name]), f"Pareto front, {name}")
    print("\nTargets (the row with the best selection return among those allowed):\n")
    for env, allowed, target, ok in TARGETS:
        candidates = [r for r in rows if r["env"] == env and ok(r)]
        if not candidates:
            continue
        best = max(candidates, key=lambda r: r["selection_return"])
        hit = [r for r in candidates if r["return_mean"] >= target]
        verdict = "met" if best["return_mean"] >= target else "NOT met"
        print(
            f"- {env}, {allowed}, target {target:g}: selected {best['algorithm']} "
            f"{best['split']} depth {best['depth']} {'refined' if best['refined'] else 'plain'}: "
            f"{best['return_mean']:.2f} ± {best['return_ci95']:.2f}, fidelity "
            f"{best['fidelity_expert_states']:.1%} -> {verdict}"
            f"; rows at or above the target: {len(hit)} of {len(candidates)}"
        )
    timed = [r for r in rows if r["refined"] and "refine_seconds_warm" in r]
    for r in timed:
        print(
            f"- refine {r['env']} {r['algorithm']} {r['split']} depth 3: "
            f"{r['refine_seconds']:.1f} s "
            f"(first call, with compilation), {r['refine_seconds_warm']:.1f} s (again); "
            f"same tree: {r['refine_repeats_bit_for_bit']}"
        )


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        description="Every extractor x {plain, refined} x depth on the zoo experts.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    parser.add_argument("--envs", default="all", help="comma-separated, or 'all'")
    parser.add_argument("--algorithms", default="bc,dagger,viper")
    parser.add_argument("--depths", default="1,2,3")
    parser.add_argument("--splits", default="axis,oblique")
    parser.add_argument("--seed", type=int, default=0)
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
        help="cost-complexity pruning of every fit (default: each config's, the paper's 0.013; "
        "for regression trees it is in squared action units, where 0.013 prunes most splits)",
    )
    parser.add_argument(
        "--no-weights", action="store_true", help="oblique rows: refine thresholds only"
    )
    parser.add_argument(
        "--quick", action="store_true", help="CartPole, bc, depth 1, 50 episodes (smoke test)"
    )
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT)
    parser.add_argument(
        "--tables-from",
        nargs="+",
        type=Path,
        metavar="JSON",
        help="print the tables of earlier runs' JSON files together (rows concatenated, "
        "nothing re-run): e.g. an axis run and an oblique run",
    )
    args = parser.parse_args(argv)
    if args.tables_from:
        print_tables([r for f in args.tables_from for r in json.loads(f.read_text())["rows"]])
        return 0
    if args.ccp_alpha is not None:
        PRUNING["ccp_alpha"] = args.ccp_alpha
    if args.quick:
        args.envs, args.algorithms, args.depths = "CartPole-v1", "bc", "1"
        args.episodes, args.test_episodes, args.generations = 50, 20, 5
    names = list(envs.ENV_NAMES) if args.envs == "all" else args.envs.split(",")
    algos = args.algorithms.split(",")
    depths = [int(d) for d in args.depths.split(",")]
    splits = args.splits.split(",")

    rows = []
    for name in names:
        expert = zoo.zoo_expert(name)
        test_set = protocol.expert_test_set(name, expert, seed=0, n_episodes=args.test_episodes)
        for algo, split, depth in ((a, s, d) for a in algos for s in splits for d in depths):
            started = time.perf_counter()
            ex = ALGORITHMS[algo](name, expert, depth, args.seed, split)
            extract_s = time.perf_counter() - started
            settings = dict(
                seed=args.seed,
                population=args.population,
                generations=args.generations,
                episodes=args.refine_episodes,
                leaves=args.leaves,
                weights=split == "oblique" and not args.no_weights,
                n_eval_episodes=args.episodes,
                test_set=test_set,
            )
            started = time.perf_counter()
            r = refinement.refine(name, ex, expert, **settings)
            refine_s = time.perf_counter() - started
            extra = {"refine_seconds": refine_s, "extract_seconds": extract_s}
            if depth == 3:  # the same call again: warm timing, and determinism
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
            rows.append(
                row_of(
                    name, algo, split, depth, args.seed, False, r.before, n_leaves, extract_s,
                    r.selection_returns["original"], extra,
                )
            )  # fmt: skip
            rows.append(
                row_of(
                    name, algo, split, depth, args.seed, True, r.after, n_leaves,
                    extract_s + refine_s, r.selection_returns[r.selected],
                    {**extra, "selected": r.selected},
                )
            )  # fmt: skip
            b, a = rows[-2], rows[-1]
            print(
                f"{name:<15} {algo:<7} {split:<8} depth {depth}  plain {b['return_mean']:8.2f} "
                f"({b['fidelity_expert_states']:.1%})  refined {a['return_mean']:8.2f} "
                f"({a['fidelity_expert_states']:.1%})  extract {extract_s:.0f} s, refine "
                f"{refine_s:.1f} s",
                flush=True,
            )

    print_tables(rows)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(
        json.dumps(
            {"machine": machine_info(), "args": vars(args) | {"out": str(args.out)}, "rows": rows},
            indent=2,
        )
        + "\n"
    )
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
