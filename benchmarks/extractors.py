"""Every extractor on the SAME zoo expert, seeds and evaluation: the comparison the paper could
not make (its rows came from different people and different experts).

For each environment and algorithm: the best tree over ``--depths`` and ``--seeds`` by the
algorithm's own selection, then evaluated on ``--episodes`` fresh episodes (mean, 95% interval)
with fidelity on 100 expert episodes and on the tree's own states. Not asserted.

    python benchmarks/extractors.py                          # depth 3, seed 0, 500 episodes
    python benchmarks/extractors.py --depths 1,2,3 --seeds 0,1
    python benchmarks/extractors.py --envs continuous --algorithms bc,dagger --depths 1,2,3 \
        --per-depth                                          # Pendulum, MountainCarContinuous

Continuous actions (``--envs continuous``): regression trees; fidelity is the fraction of states
where the tree's action is within 10% of the action range of the expert's (the row says so), with
the mean absolute action error and R^2 beside it. AggreVaTe refuses continuous actions and is
skipped there; VIPER weighs states by the zoo TD3 expert's critic, and GAIL's cost options use
the same critic spread.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from gailjax import envs, metrics, protocol
from gailjax.algorithms import GAILConfig, aggrevate, behavioural_cloning, dagger, gail, viper
from gailjax.experts import zoo
from gailjax.provenance import machine_info
from gailjax.sweep.tables import mean_ci95

DEFAULT_OUT = Path(__file__).resolve().parent / "results" / "extractors.json"
PUBLISHED_VIPER = {  # the sibling study's VIPER row (depth <= 3): return, fidelity
    "CartPole-v1": (500.0, 0.628),
    "MountainCar-v0": (-111.2, 0.971),
    "Acrobot-v1": (-84.3, 0.821),
}
CONTINUOUS_ALGORITHMS = ("bc", "dagger", "viper", "gail")  # AggreVaTe refuses them
PRUNING: dict = {}  # --ccp-alpha: the pruning of every fit (default: each config's own)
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


def selection_score(extraction):
    """The algorithm's own score of the tree it selected (for VIPER: its last halving round)."""
    return extraction.selected.reward.mean


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        description="BC, GAIL, DAgger, VIPER and AggreVaTe on the same zoo experts.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    parser.add_argument(
        "--envs",
        default="all",
        help="comma-separated, 'all' (the discrete ones) or 'continuous' (Pendulum-v1, "
        "MountainCarContinuous-v0)",
    )
    parser.add_argument("--algorithms", default=",".join(ALGORITHMS))
    parser.add_argument("--depths", default="3")
    parser.add_argument("--seeds", default="0")
    parser.add_argument("--episodes", type=int, default=500, help="evaluation episodes (>= 500)")
    parser.add_argument(
        "--per-depth",
        action="store_true",
        help="one row per depth (the best over --seeds) instead of the best over all depths",
    )
    parser.add_argument(
        "--ccp-alpha",
        type=float,
        default=None,
        help="cost-complexity pruning of every fit (default: each config's, the paper's 0.013; "
        "for regression trees it is in squared action units, where 0.013 prunes most splits)",
    )
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT)
    args = parser.parse_args(argv)
    if args.ccp_alpha is not None:
        PRUNING["ccp_alpha"] = args.ccp_alpha
    names = {"all": list(envs.ENV_NAMES), "continuous": list(envs.CONTINUOUS_ENV_NAMES)}.get(
        args.envs, args.envs.split(",")
    )
    algos = args.algorithms.split(",")
    depths = [int(d) for d in args.depths.split(",")]
    seeds = [int(s) for s in args.seeds.split(",")]

    rows = []
    for name in names:
        expert = zoo.zoo_expert(name)
        # the protocol's shared test set; every tree below is measured on it, and on the
        # evaluation episodes of its own seed (independent of its training and selection)
        test_set = protocol.expert_test_set(name, expert, seed=0, n_episodes=100)
        continuous = envs.make(name).continuous
        for algo, depth_group in [
            (a, group)
            for a in algos
            for group in ([[d] for d in depths] if args.per_depth else [depths])
        ]:
            if continuous and algo not in CONTINUOUS_ALGORITHMS:
                print(f"{name:<15} {algo:<10} skipped: discrete actions only", flush=True)
                continue
            started = time.perf_counter()
            best = None
            for depth in depth_group:
                for seed in seeds:
                    ex = ALGORITHMS[algo](name, expert, depth, seed)
                    bc_score = None
                    if algo == "bc":  # BC has no selection step: score it on selection episodes
                        selection = protocol.algorithm_keys(seed).selection
                        bc_score = metrics.evaluate(name, ex.policy, selection, 50).mean
                    score = bc_score if bc_score is not None else selection_score(ex)
                    if best is None or score > best[0]:
                        best = (score, depth, seed, ex)
            seconds = time.perf_counter() - started
            _, depth, seed, ex = best
            m = protocol.evaluate_tree(
                name, expert, ex, seed=seed, n_episodes=args.episodes, test_set=test_set
            ).record
            rows.append(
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
                    "mean_abs_error_own_states": m.mean_abs_error_own_states,
                    "r2_own_states": m.r2_own_states,
                }
            )
            r = rows[-1]
            print(
                f"{name:<15} {algo:<10} depth {depth}  {r['return_mean']:8.2f} +- "
                f"{r['return_ci95']:5.2f}  (expert {r['expert_return']:.2f})  fidelity "
                f"{r['fidelity_expert_states']:6.1%}  own {r['fidelity_own_states']:6.1%}"
                + (
                    f"  within {m.fidelity_tolerance:g} of the range; MAE "
                    f"{m.mean_abs_error_expert_states:.3f}, R^2 {m.r2_expert_states:.2f}"
                    if continuous
                    else ""
                )
                + f"  ({seconds:.0f} s)",
                flush=True,
            )

    print(
        "\n| env | algorithm | depth | return (95% CI) | expert return | fidelity | "
        "own-state fidelity | fidelity definition | MAE / R^2 (expert states) | published VIPER |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        published = PUBLISHED_VIPER.get(r["env"])
        shown = "-" if published is None else f"{published[0]} / {published[1]:.1%}"
        definition = (
            "exact match"
            if r["fidelity_definition"] == "exact"
            else f"within {r['fidelity_tolerance']:g} x range"
        )
        errors = (
            "-"
            if r["r2_expert_states"] is None
            else f"{r['mean_abs_error_expert_states']:.3f} / {r['r2_expert_states']:.2f}"
        )
        print(
            f"| {r['env']} | {r['algorithm']} | {r['depth']} | {r['return_mean']:.2f} ± "
            f"{r['return_ci95']:.2f} | {r['expert_return']:.2f} | "
            f"{r['fidelity_expert_states']:.1%} | {r['fidelity_own_states']:.1%} | "
            f"{definition} | {errors} | {shown} |"
        )
    info = machine_info()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(
        json.dumps(
            {"machine": info, "args": vars(args) | {"out": str(args.out)}, "rows": rows}, indent=2
        )
        + "\n"
    )
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
