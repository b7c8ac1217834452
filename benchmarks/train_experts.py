"""Training time of each zoo expert (JAX DQN, whole loop in one jit) on this machine.

For each environment: train its zoo configuration (wall time, compilation included: what a user
waits for), then evaluate the greedy expert over 100 episodes. Target: <= 60 s per environment.
Nothing is written to the zoo; ``gailjax train-expert`` does that.

    python benchmarks/train_experts.py                    # all three environments
    python benchmarks/train_experts.py --env Acrobot-v1   # one
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import record  # benchmarks/record.py: results as data

from gailjax import envs, metrics
from gailjax.experts import dqn, zoo

TARGET_SECONDS = 60.0
DEFAULT_OUT = Path(__file__).resolve().parent / "results" / "train_experts.json"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        description="Time DQN training of each zoo expert (target <= 60 s per environment).",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    parser.add_argument("--env", action="append", choices=envs.ENV_NAMES, help="repeatable")
    parser.add_argument("--seed", type=int, default=None, help="default: each zoo seed")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help="JSON results")
    args = parser.parse_args(argv)
    names = args.env or list(envs.ENV_NAMES)

    rows = []
    for name in names:
        config, zoo_seed = zoo.zoo_config(name)
        seed = zoo_seed if args.seed is None else args.seed
        started = time.perf_counter()
        result = dqn.train(name, config, seed, progress=True)
        seconds = time.perf_counter() - started
        stats = metrics.episode_returns(name, result.expert, zoo.EVAL_SEED, zoo.EVAL_EPISODES)
        rows.append(
            {
                "env": name,
                "seed": seed,
                "seconds": seconds,
                "env_steps": config.total_steps,
                "env_steps_per_s": config.total_steps / seconds,
                "return": stats.to_dict(),
                "best_training_eval": result.best_eval_return,
            }
        )

    print()
    header = f"{'environment':<16} {'train s':>8} {'env steps/s':>12} {'return (100 episodes)':>26}"
    print(f"{header}  <= 60 s")
    print("-" * 78)
    for r in rows:
        ret = f"{r['return']['mean']:.2f} +- {r['return']['std']:.2f}"
        ok = "yes" if r["seconds"] <= TARGET_SECONDS else "NO"
        print(f"{r['env']:<16} {r['seconds']:>8.1f} {r['env_steps_per_s']:>12,.0f} {ret:>26}  {ok}")
    table = record.table(
        "DQN training of each zoo expert (wall time, compilation included)",
        ["environment", "seed", "train s", "env steps/s", "return (100 episodes)", "<= 60 s"],
        [
            [
                r["env"],
                r["seed"],
                f"{r['seconds']:.1f}",
                f"{r['env_steps_per_s']:,.0f}",
                f"{r['return']['mean']:.2f} ± {r['return']['std']:.2f} (std)",
                "yes" if r["seconds"] <= TARGET_SECONDS else "NO",
            ]
            for r in rows
        ],
    )
    record.save(args.out, "train_experts", {"rows": rows}, [table], argv)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
