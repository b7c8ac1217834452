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
  gailjax extract                                   # CartPole-v1 zoo DQN, BC, depth 3, seed 0
  gailjax extract --env MountainCar-v0 --depth 2 --out runs/mc
  gailjax extract --expert my_expert.msgpack        # an expert from `gailjax train-expert`
  gailjax train-expert --env Acrobot-v1 --seed 0 --out acrobot.msgpack
  gailjax envs                                      # environments, features, actions, zoo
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
        default="zoo",
        metavar="zoo|controller|FILE",
        help=(
            "the policy to explain: 'zoo' is the shipped DQN expert, 'controller' the built-in "
            "closed-form controller, FILE a .msgpack expert written by `gailjax train-expert`"
        ),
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

    tr = sub.add_parser(
        "train-expert",
        help="train a DQN expert (reproduces a zoo expert with its seed)",
        description=(
            "Train a double-DQN expert with the zoo's configuration for --env, evaluate it over "
            "100 episodes, and write FILE (.msgpack parameters) and its .json metadata beside "
            "it. With the zoo's seed (0) this reproduces the shipped expert."
        ),
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    tr.add_argument("--env", default="CartPole-v1", choices=ENV_NAMES, help="environment")
    tr.add_argument(
        "--seed", type=int, default=None, help="training seed (default: the zoo expert's seed)"
    )
    tr.add_argument("--out", type=Path, required=True, help="output .msgpack file")
    tr.add_argument(
        "--total-steps",
        type=int,
        default=None,
        help="environment steps to train for (default: the zoo configuration's)",
    )
    tr.set_defaults(func=cmd_train_expert)

    ls = sub.add_parser(
        "envs", help="list the built-in environments, their features, actions and zoo experts"
    )
    ls.set_defaults(func=cmd_envs)
    return parser


def cmd_train_expert(args) -> int:
    from gailjax.experts import zoo

    if args.out.suffix != ".msgpack":
        raise ValueError(f"--out: expert files end in .msgpack, got {str(args.out)!r}")
    overrides = {}
    if args.total_steps is not None:
        if args.total_steps < 1:
            raise ValueError(f"--total-steps: expected >= 1, got {args.total_steps}")
        overrides["total_steps"] = args.total_steps
    meta = zoo.train_and_save(args.env, args.out, args.seed, progress=True, **overrides)
    ev = meta["evaluation"]
    print(
        f"{args.env}: trained in {meta['training']['seconds']:.1f} s; return over "
        f"{ev['n_episodes']} episodes {ev['mean']:.2f} +- {ev['std']:.2f} "
        f"(min {ev['min']:g}, max {ev['max']:g})"
    )
    print(f"wrote {args.out} and {zoo.metadata_path(args.out)}")
    return 0


def cmd_envs(args) -> int:
    from gailjax import envs
    from gailjax.experts import zoo

    for name in envs.ENV_NAMES:
        spec = envs.make(name)
        print(f"{name}  (episodes up to {spec.max_steps} steps)")
        print(f"  features: {', '.join(spec.feature_names)}")
        print(f"  actions:  {', '.join(f'{i}={a}' for i, a in enumerate(spec.action_names))}")
        path = zoo.zoo_path(name)
        if path.exists():
            ev = zoo.read_metadata(path)["evaluation"]
            print(
                f"  zoo expert: DQN, return {ev['mean']:.2f} +- {ev['std']:.2f} over "
                f"{ev['n_episodes']} episodes"
            )
    return 0


def cmd_extract(args) -> int:
    import jax

    from gailjax import algorithms, envs, metrics, trees
    from gailjax.experts.zoo import resolve_expert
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
    expert = resolve_expert(args.expert, env)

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
        "expert": {"spec": args.expert, "name": expert.name},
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
    except (ValueError, TypeError, FileNotFoundError) as err:
        print(f"gailjax {args.command}: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
