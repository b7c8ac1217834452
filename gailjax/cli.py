"""The ``gailjax`` command line: ``gailjax extract`` (the main job) and ``gailjax envs``."""

from __future__ import annotations

import argparse
import json
import pickle
import sys
import time
from pathlib import Path

from gailjax import __version__

EPILOG = """examples:
  gailjax extract                                   # CartPole-v1, BC, depth 3, seed 0
  gailjax extract --env MountainCar-v0 --depth 2 --out runs/mc
  gailjax envs                                      # environments, features and actions
"""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="gailjax",
        description=(
            "Extract a small, readable decision tree from a black-box RL policy and measure "
            "how good (reward) and how faithful (fidelity) it is."
        ),
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"gailjax {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    from gailjax.envs import ENV_NAMES

    ex = sub.add_parser(
        "extract",
        help="extract a decision tree from an expert and evaluate it (the main job)",
        description=(
            "Extract a decision tree from an expert policy, print its rules, its reward "
            "(mean +- std over evaluation episodes) and its fidelity to the expert, and write "
            "results.json, tree.pkl (a plain scikit-learn DecisionTreeClassifier) and rules.txt "
            "into --out."
        ),
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    ex.add_argument("--env", default="CartPole-v1", choices=ENV_NAMES, help="environment")
    ex.add_argument(
        "--expert",
        default="controller",
        choices=["controller"],
        help="the policy to explain: 'controller' is the built-in closed-form controller",
    )
    ex.add_argument("--algo", default="bc", choices=["bc"], help="extraction algorithm")
    ex.add_argument("--depth", type=int, default=3, help="maximum tree depth (>= 1)")
    ex.add_argument("--seed", type=int, default=0, help="random seed (same seed, same tree)")
    ex.add_argument(
        "--ccp-alpha", type=float, default=0.013, help="cost-complexity pruning (paper: 0.013)"
    )
    ex.add_argument(
        "--n-expert-episodes",
        type=int,
        default=10,
        help="expert episodes the tree is fitted on (the paper's BC baseline used 1)",
    )
    ex.add_argument(
        "--n-eval-episodes",
        type=int,
        default=100,
        help="episodes for the reward, and expert episodes in the fidelity test set",
    )
    ex.add_argument(
        "--pairing",
        default="state",
        choices=["state", "next_state"],
        help="'next_state' reproduces the original code's shifted (s_{t+1}, a_t) pairs",
    )
    ex.add_argument(
        "--out",
        type=Path,
        default=None,
        help="output folder (default: runs/<env>-<algo>-depth<D>-seed<S>)",
    )
    ex.set_defaults(func=cmd_extract)

    ls = sub.add_parser("envs", help="list the built-in environments with features and actions")
    ls.set_defaults(func=cmd_envs)
    return parser


def cmd_envs(args) -> int:
    from gailjax import envs

    for name in envs.ENV_NAMES:
        spec = envs.make(name)
        print(f"{name}  (episodes up to {spec.max_steps} steps)")
        print(f"  features: {', '.join(spec.feature_names)}")
        print(f"  actions:  {', '.join(f'{i}={a}' for i, a in enumerate(spec.action_names))}")
    return 0


def cmd_extract(args) -> int:
    import jax

    from gailjax import algorithms, envs, metrics, policies, trees
    from gailjax.provenance import versions

    if args.depth < 1:
        raise ValueError(f"--depth: a tree needs depth >= 1, got {args.depth}")
    for flag in ("n_expert_episodes", "n_eval_episodes"):
        if getattr(args, flag) < 1:
            raise ValueError(
                f"--{flag.replace('_', '-')}: expected >= 1, got {getattr(args, flag)}"
            )
    out = args.out or Path("runs") / f"{args.env}-{args.algo}-depth{args.depth}-seed{args.seed}"
    env = envs.make(args.env)
    expert = policies.controller(args.env)

    started = time.perf_counter()
    _say(f"extracting a depth-{args.depth} tree from the {expert.name} with {args.algo} ...")
    extraction = algorithms.behavioural_cloning(
        env,
        expert,
        depth=args.depth,
        n_expert_episodes=args.n_expert_episodes,
        ccp_alpha=args.ccp_alpha,
        pairing=args.pairing,
        seed=args.seed,
    )
    _say(f"evaluating over {args.n_eval_episodes} episodes ...")
    key_eval = jax.random.fold_in(jax.random.key(args.seed), 1)
    expert_reward = metrics.evaluate(env, expert, key_eval, args.n_eval_episodes)
    tree_metrics = metrics.evaluate_policy_against_expert(
        env, extraction.policy, expert, key_eval, n_episodes=args.n_eval_episodes
    )
    elapsed = time.perf_counter() - started

    rules = trees.rules(extraction.arrays, env.feature_names, env.action_names)
    print()
    print(
        f"Decision tree ({args.algo}, depth <= {args.depth}, "
        f"{extraction.arrays.n_leaves} leaves) for {env.name}:"
    )
    print(_indent(rules))
    print()
    print(f"reward (tree)            {tree_metrics.reward}")
    print(f"reward (expert)          {expert_reward}")
    print(f"fidelity, expert states  {tree_metrics.fidelity_expert_states:.2%}")
    print(f"fidelity, tree's states  {tree_metrics.fidelity_own_states:.2%}")
    print(f"expert pairs fitted on   {extraction.n_expert_pairs}")

    out.mkdir(parents=True, exist_ok=True)
    results = {
        "env": env.name,
        "algorithm": args.algo,
        "expert": expert.name,
        "config": {**extraction.config, "n_eval_episodes": args.n_eval_episodes},
        "metrics": {**tree_metrics.to_dict(), "expert_reward": expert_reward.to_dict()},
        "n_expert_pairs": extraction.n_expert_pairs,
        "n_leaves": extraction.arrays.n_leaves,
        "feature_names": list(env.feature_names),
        "action_names": list(env.action_names),
        "rules": rules,
        "seconds": elapsed,
        "versions": versions(),
    }
    _write_atomic(out / "results.json", json.dumps(results, indent=2).encode())
    _write_atomic(out / "tree.pkl", pickle.dumps(extraction.tree))
    _write_atomic(out / "rules.txt", (rules + "\n").encode())
    print(f"\nwrote {out}/results.json, tree.pkl (scikit-learn) and rules.txt in {elapsed:.1f} s")
    return 0


def _write_atomic(path: Path, data: bytes) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_bytes(data)
    tmp.replace(path)


def _indent(text: str) -> str:
    return "\n".join("  " + line for line in text.splitlines())


def _say(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 2
    try:
        return args.func(args)
    except (ValueError, TypeError) as err:
        print(f"gailjax {args.command}: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
