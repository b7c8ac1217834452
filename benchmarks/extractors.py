"""Every extractor on the SAME zoo expert, seeds and evaluation: the comparison the paper could
not make (its rows came from different people and different experts).

For each environment, algorithm, depth and seed: the tree the algorithm selects (on its
selection stream), evaluated on ``--episodes`` episodes of the seed's evaluation stream, with
fidelity on 100 expert episodes (one shared test set) and on the tree's own states. A row is
the median over ``--seeds`` seeds with the 95% t-interval of the mean (benchmarks/seeds.py);
every algorithm is paired with ``--baseline`` seed by seed. Not asserted.

    python benchmarks/extractors.py                          # depth 3, seeds 0-4, 500 episodes
    python benchmarks/extractors.py --depths 1,2,3 --seeds 10
    python benchmarks/extractors.py --envs continuous --algorithms bc,dagger,viper,gail

Continuous actions (``--envs continuous``): regression trees; fidelity is the fraction of states
where the tree's action is within 10% of the action range of the expert's (the row says so), with
the mean absolute action error and R^2 beside it. AggreVaTe refuses continuous actions and is
skipped there; VIPER weighs states by the zoo TD3 expert's critic, and GAIL's cost options use
the same critic spread.
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import record  # benchmarks/: results as data
import render_results
import seeds

from gailjax import envs, protocol
from gailjax.algorithms import GAILConfig, aggrevate, behavioural_cloning, dagger, gail, viper
from gailjax.experts import zoo
from gailjax.settings import SPLITS
from gailjax.sweep.tables import mean_ci95

DEFAULT_OUT = Path(__file__).resolve().parent / "results" / "extractors.json"
PUBLISHED_VIPER = {  # the sibling study's VIPER row (depth <= 3): return, fidelity
    "CartPole-v1": (500.0, 0.628),
    "MountainCar-v0": (-111.2, 0.971),
    "Acrobot-v1": (-84.3, 0.821),
}
SPLIT_TITLES = {  # the summary table's title says which splits
    "axis": "",
    "oblique": ", oblique trees",
    "oblique-node": ", oblique trees (each split's own discriminants, all features)",
}
CONTINUOUS_ALGORITHMS = ("bc", "dagger", "viper", "gail")  # AggreVaTe refuses them
PRUNING: dict = {}  # --ccp-alpha: the pruning of every fit (default: each config's own)
# and --split: every tree's (AggreVaTe's too)
ALGORITHMS = {
    "bc": lambda env, e, d, s: behavioural_cloning(
        env, e, depth=d, n_expert_episodes=10, seed=s, **PRUNING
    ),
    "gail": lambda env, e, d, s: gail(
        env,
        e,
        GAILConfig(
            depth=d,
            own_generator_trajectories=True,
            access_to_expert=True,
            sample_with_cost=True,
            discriminate_with_cost=True,
            **PRUNING,
        ),
        seed=s,
    ),
    "dagger": lambda env, e, d, s: dagger(env, e, depth=d, seed=s, **PRUNING),
    "viper": lambda env, e, d, s: viper(env, e, depth=d, seed=s, **PRUNING),
    "aggrevate": lambda env, e, d, s: aggrevate(env, e, depth=d, seed=s, **PRUNING),
}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        description="BC, GAIL, DAgger, VIPER and AggreVaTe on the same zoo experts, over seeds.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    parser.add_argument(
        "--envs",
        default="all",
        help="comma-separated names, 'all' (the discrete ones) and 'continuous' (Pendulum-v1, "
        "MountainCarContinuous-v0)",
    )
    parser.add_argument("--algorithms", default=",".join(ALGORITHMS))
    parser.add_argument("--depths", default="3", help="one row per depth")
    parser.add_argument(
        "--seeds",
        default="5",
        help="a count N (seeds 0..N-1) or a comma-separated list ('7,' for seed 7 alone)",
    )
    parser.add_argument("--episodes", type=int, default=500, help="evaluation episodes (>= 500)")
    parser.add_argument(
        "--baseline", default="bc", help="the algorithm every other is paired against"
    )
    parser.add_argument(
        "--ccp-alpha",
        type=float,
        default=None,
        help="cost-complexity pruning of every fit (default: each config's own)",
    )
    parser.add_argument(
        "--split",
        default="axis",
        choices=SPLITS,
        help="every tree's splits (oblique: weighted sums of two features; oblique-node: of "
        "all features, each split's own discriminants)",
    )
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT)
    args = parser.parse_args(argv)
    if args.ccp_alpha is not None:
        PRUNING["ccp_alpha"] = args.ccp_alpha
    if args.split != "axis":
        PRUNING["split"] = args.split
    groups = {"all": list(envs.ENV_NAMES), "continuous": list(envs.CONTINUOUS_ENV_NAMES)}
    names = [n for token in args.envs.split(",") for n in groups.get(token, [token])]
    algos = args.algorithms.split(",")
    depths = [int(d) for d in args.depths.split(",")]
    seed_values = seeds.seed_list(args.seeds)

    runs = []  # one per (env, algorithm, depth, seed)
    for name in names:
        expert = zoo.zoo_expert(name)
        # the protocol's shared test set; every tree below is measured on it, and on the
        # evaluation episodes of its own seed (independent of its training and selection)
        test_set = protocol.expert_test_set(name, expert, seed=0, n_episodes=100)
        continuous = envs.make(name).continuous
        for algo, depth in ((a, d) for a in algos for d in depths):
            if continuous and algo not in CONTINUOUS_ALGORITHMS:
                print(f"{name:<15} {algo:<10} skipped: discrete actions only", flush=True)
                continue
            for seed in seed_values:
                started = time.perf_counter()
                ex = ALGORITHMS[algo](name, expert, depth, seed)
                seconds = time.perf_counter() - started
                m = protocol.evaluate_tree(
                    name, expert, ex, seed=seed, n_episodes=args.episodes, test_set=test_set
                ).record
                runs.append(
                    {
                        "env": name,
                        "algorithm": algo,
                        "depth": depth,
                        "seed": seed,
                        "return_mean": m.reward.mean,
                        "return_std": m.reward.std,
                        "return_ci95": mean_ci95(m.reward.returns)[1],
                        "n_episodes": m.reward.n_episodes,
                        "fidelity_expert_states": m.fidelity_expert_states,
                        "fidelity_own_states": m.fidelity_own_states,
                        "n_leaves": ex.arrays.n_leaves,
                        "seconds": seconds,
                        "expert_return": m.expert_reward.mean,  # the same start states
                        "fidelity_definition": m.fidelity_definition,
                        "fidelity_tolerance": m.fidelity_tolerance,
                        "mean_abs_error_expert_states": m.mean_abs_error_expert_states,
                        "r2_expert_states": m.r2_expert_states,
                    }
                )
                r = runs[-1]
                print(
                    f"{name:<15} {algo:<10} depth {depth} seed {seed}  "
                    f"{r['return_mean']:8.2f} (expert {r['expert_return']:.2f})  fidelity "
                    f"{r['fidelity_expert_states']:6.1%}  own {r['fidelity_own_states']:6.1%}  "
                    f"{r['n_leaves']} leaves  ({seconds:.1f} s)",
                    flush=True,
                )

    rows, comparisons = summarise(runs, args.baseline)
    tables = [
        summary_table(rows, args.episodes, args.split),
        comparison_table(comparisons, args.baseline),
    ]
    for t in tables:
        print()
        print(render_results.markdown_table(t))
    payload = {"args": vars(args), "rows": rows, "comparisons": comparisons, "runs": runs}
    record.save(args.out, "extractors", payload, tables, argv)
    return 0


def summarise(runs: list[dict], baseline: str) -> tuple[list[dict], list[dict]]:
    """Per (env, algorithm, depth): every figure over seeds; and each algorithm paired with
    ``baseline`` on the seeds both ran (same seed: same expert data, same evaluation episodes)."""
    groups: dict[tuple, list[dict]] = {}
    for r in runs:
        groups.setdefault((r["env"], r["algorithm"], r["depth"]), []).append(r)
    rows = []
    for (env, algo, depth), group in groups.items():
        rows.append(
            {
                "env": env,
                "algorithm": algo,
                "depth": depth,
                "seeds": [r["seed"] for r in group],
                "return": seeds.summary([r["return_mean"] for r in group]),
                "fidelity_expert_states": seeds.summary(
                    [r["fidelity_expert_states"] for r in group]
                ),
                "fidelity_own_states": seeds.summary([r["fidelity_own_states"] for r in group]),
                "n_leaves": seeds.summary([r["n_leaves"] for r in group]),
                "seconds": seeds.summary([r["seconds"] for r in group]),
                "expert_return": seeds.summary([r["expert_return"] for r in group]),
                "fidelity_definition": group[0]["fidelity_definition"],
                "fidelity_tolerance": group[0]["fidelity_tolerance"],
            }
        )
    comparisons = []
    for (env, algo, depth), group in groups.items():
        base = groups.get((env, baseline, depth))
        if algo == baseline or base is None:
            continue
        by_seed = {r["seed"]: r for r in base}
        common = [r for r in group if r["seed"] in by_seed]
        if not common:
            continue
        comparisons.append(
            {
                "env": env,
                "algorithm": algo,
                "baseline": baseline,
                "depth": depth,
                "seeds": [r["seed"] for r in common],
                "return": seeds.paired(
                    [r["return_mean"] for r in common],
                    [by_seed[r["seed"]]["return_mean"] for r in common],
                ),
                "fidelity_expert_states": seeds.paired(
                    [r["fidelity_expert_states"] for r in common],
                    [by_seed[r["seed"]]["fidelity_expert_states"] for r in common],
                ),
            }
        )
    return rows, comparisons


def summary_table(rows: list[dict], episodes: int, split: str = "axis") -> dict:
    def definition(r):
        if r["fidelity_definition"] == "exact":
            return "exact match"
        return f"within {r['fidelity_tolerance']:g} x range"

    def published(r):
        p = PUBLISHED_VIPER.get(r["env"])
        return "-" if p is None else f"{p[0]} / {p[1]:.1%}"

    n = sorted({r["return"]["n_seeds"] for r in rows}) or [0]
    return record.table(
        f"Every extractor on the same zoo expert{SPLIT_TITLES[split]}: "
        f"median over {'/'.join(map(str, n))} seeds "
        f"(mean ± 95% t-interval across seeds); each seed's return is over {episodes} "
        "evaluation episodes of its own evaluation stream",
        [
            "env",
            "algorithm",
            "depth",
            "return",
            "seed range",
            "expert",
            "fidelity",
            "own-state fidelity",
            "leaves",
            "s per extraction",
            "fidelity is",
            "published VIPER",
        ],
        [
            [
                r["env"],
                r["algorithm"],
                r["depth"],
                seeds.cell(r["return"]),
                f"{r['return']['min']:.1f} .. {r['return']['max']:.1f}",
                f"{r['expert_return']['median']:.1f}",
                f"{r['fidelity_expert_states']['median']:.1%}",
                f"{r['fidelity_own_states']['median']:.1%}",
                f"{r['n_leaves']['median']:g}",
                f"{r['seconds']['median']:.1f}",
                definition(r),
                published(r),
            ]
            for r in rows
        ],
    )


def comparison_table(comparisons: list[dict], baseline: str) -> dict:
    def diff(p, fmt):
        ci = "" if math.isnan(p["ci95"]) else f" ± {p['ci95']:{fmt}}"
        return f"{p['mean_difference']:+{fmt}}{ci}"

    return record.table(
        f"Paired against {baseline}: the per-seed difference (same seed: same expert data, same "
        "evaluation episodes), mean ± 95% t-interval; 'higher'/'lower' only where the interval "
        "excludes 0",
        ["env", "algorithm", "depth", "return difference", "wins", "verdict", "fidelity diff."],
        [
            [
                c["env"],
                c["algorithm"],
                c["depth"],
                diff(c["return"], ".1f"),
                f"{c['return']['wins']}/{c['return']['n_seeds']}",
                c["return"]["verdict"],
                diff(c["fidelity_expert_states"], ".3f"),
            ]
            for c in comparisons
        ],
    )


if __name__ == "__main__":
    raise SystemExit(main())
