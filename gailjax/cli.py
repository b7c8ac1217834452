"""The ``gailjax`` command line: ``gailjax extract`` (the main job), ``gailjax report``,
``gailjax train-expert`` and ``gailjax envs``."""

from __future__ import annotations

import argparse
import json
import os
import pickle
import sys
import time
from pathlib import Path

from gailjax import __version__
from gailjax.errors import GailjaxError, GailjaxFileNotFoundError
from gailjax.files import prepare_output_folder, read_json, write_atomic

EPILOG = """examples:
  gailjax extract                                   # CartPole-v1 zoo DQN, BC, depth 3, seed 0
  gailjax extract --env MountainCar-v0 --depth 2 --out runs/mc
  gailjax extract --algo gail --all-options         # the paper's GAIL, all four options
  gailjax extract --algo viper --env Acrobot-v1     # VIPER on the same zoo expert
  gailjax extract --expert my_expert.msgpack        # an expert from `gailjax train-expert`
  gailjax extract --env MountainCar-v0 --report     # also write the insight report (HTML)
  gailjax report runs/CartPole-v1-bc-depth3-seed0   # the report of an earlier extract
  gailjax train-expert --env Acrobot-v1 --seed 0 --out acrobot.msgpack
  gailjax sweep --preset paper --out runs/paper      # the paper's grid, resumable
  gailjax tables runs/paper                         # rebuild its tables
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
    compiling = argparse.ArgumentParser(add_help=False)
    compiling.add_argument(
        "--no-cache",
        action="store_true",
        help="do not use the persistent compilation cache ($GAILJAX_CACHE_DIR, default "
        "~/.cache/gailjax/jax-VERSION), where compiled programs are kept for later commands",
    )

    from gailjax.envs import ENV_NAMES

    ex = sub.add_parser(
        "extract",
        parents=[compiling],
        help="extract a decision tree from an expert and evaluate it (the main job)",
        description=(
            "Extract a decision tree from an expert policy, print its rules, its reward "
            "(mean +- std over evaluation episodes) and its fidelity to the expert, and write "
            "results.json, tree.json (the tree as data), tree.pkl (a plain scikit-learn "
            "DecisionTreeClassifier, for scikit-learn users) and rules.txt "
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
    ex.add_argument(
        "--algo",
        default="bc",
        choices=["bc", "gail", "dagger", "viper", "aggrevate"],
        help="extraction algorithm: behavioural cloning, GAIL (the paper's Algorithm 1), "
        "DAgger, VIPER or AggreVaTe",
    )
    ex.add_argument("--depth", type=int, default=3, help="maximum tree depth (>= 1)")
    ex.add_argument("--seed", type=int, default=0, help="random seed (same seed, same tree)")
    ex.add_argument(
        "--ccp-alpha", type=float, default=0.013, help="cost-complexity pruning (paper: 0.013)"
    )
    ex.add_argument(
        "--n-expert-episodes",
        type=int,
        default=None,
        help="expert episodes to learn from (default: 10 for bc, 1 for gail as in the paper)",
    )
    ex.add_argument(
        "--n-eval-episodes",
        type=int,
        default=100,
        help="final evaluation: the tree's episodes for its reward (fresh, from the protocol's "
        "evaluation stream of --seed), and the expert episodes of the fidelity test set (its "
        "test-set stream)",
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
    g = ex.add_argument_group("GAIL options (with --algo gail; defaults are the paper's)")
    g.add_argument("--epochs", type=int, default=10, help="GAIL epochs")
    g.add_argument("--disc-steps", type=int, default=500, help="discriminator steps per epoch")
    g.add_argument(
        "--n-extra-episodes",
        type=int,
        default=1,
        help="tree episodes labelled by the expert per epoch (with --access-to-expert)",
    )
    g.add_argument(
        "--selection-episodes",
        type=int,
        default=50,
        help="episodes to evaluate each candidate tree for selection (and GAIL's early stop)",
    )
    g.add_argument(
        "--own-generator-trajectories",
        action="store_true",
        help="generator pairs from the tree's own rollouts, not (s, T(s)) on expert states",
    )
    g.add_argument(
        "--access-to-expert",
        action="store_true",
        help="add the tree's visited states, labelled by the expert, each epoch (DAgger step)",
    )
    g.add_argument(
        "--sample-with-cost",
        action="store_true",
        help="resample the pool with replacement, probability proportional to the action cost",
    )
    g.add_argument(
        "--discriminate-with-cost",
        action="store_true",
        help="give the discriminator the action cost as an extra feature",
    )
    g.add_argument(
        "--all-options",
        action="store_true",
        help="all four options above (the paper's best configuration)",
    )
    g.add_argument(
        "--cost",
        default="viper",
        choices=["viper", "paper_text", "paper_code"],
        help="action cost: max Q - min Q (viper), the paper's text or the paper's code formula",
    )
    g.add_argument(
        "--no-early-stop",
        action="store_true",
        help="run every epoch even when a tree matches the expert's return",
    )
    d = ex.add_argument_group("DAgger / VIPER / AggreVaTe options")
    d.add_argument("--iterations", type=int, default=10, help="rounds of data collection")
    d.add_argument(
        "--episodes-per-iteration",
        type=int,
        default=10,
        help="DAgger's episodes per round, VIPER's n_batch",
    )
    d.add_argument(
        "--beta-schedule",
        default="exponential",
        choices=["constant", "linear", "exponential"],
        help="DAgger / AggreVaTe mixture schedule (beta_0 = 1)",
    )
    d.add_argument("--beta", type=float, default=0.0, help="beta of the constant schedule")
    d.add_argument("--decay", type=float, default=0.5, help="beta_i = decay**i (exponential)")
    d.add_argument(
        "--sample-budget", type=int, default=20_000, help="VIPER's resample size per round"
    )
    d.add_argument(
        "--n-rollins", type=int, default=256, help="AggreVaTe's branched states per round"
    )
    ex.add_argument(
        "--report",
        action="store_true",
        help="also write the insight report (rules with per-leaf statistics, tree diagram, "
        "state-action and trajectory plots, report.md, self-contained report.html) into "
        "--out/report, as `gailjax report --out` would",
    )
    ex.add_argument(
        "--split",
        default="axis",
        choices=["axis", "oblique"],
        help="axis: each split tests one feature; oblique: a weighted sum of at most 2 features "
        "(bc, dagger, viper, aggrevate)",
    )
    ex.add_argument(
        "--refine",
        action="store_true",
        help="then refine the tree's thresholds for return (gailjax.refine: an evolution "
        "strategy on training episodes, chosen on selection episodes); prints reward and "
        "fidelity before and after and writes refined_tree.json and refined_rules.txt",
    )
    ex.set_defaults(func=cmd_extract)

    rp = sub.add_parser(
        "report",
        parents=[compiling],
        help="write the insight report of an extracted tree (Markdown + self-contained HTML)",
        description=(
            "Read results.json and tree.json written by `gailjax extract` into RESULTS_DIR "
            "(plain data: nothing in them can run code), "
            "resolve the same expert, and write the insight report into RESULTS_DIR/report: "
            "rules.md (the tree as if/else with per-leaf statistics on the expert's states), "
            "tree.png, state_action.png, trajectories.png, metrics.json (reward, fidelity on "
            "expert and own states, trajectory similarity, number of leaves), report.md and a "
            "self-contained report.html. The evaluation is the protocol's, as in `extract`: "
            "with the extract's seed and episode count (the defaults) the numbers repeat the "
            "extract's."
        ),
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    rp.add_argument(
        "results_dir",
        type=Path,
        metavar="RESULTS_DIR",
        help="an output folder of `gailjax extract`",
    )
    rp.add_argument(
        "--out", type=Path, default=None, help="report folder (default: RESULTS_DIR/report)"
    )
    rp.add_argument(
        "--trust-pickle",
        action="store_true",
        help="read tree.pkl where a folder has no tree.json (older extracts). Unpickling runs "
        "any code in the file: use it only for files you trust",
    )
    rp.add_argument(
        "--n-episodes",
        type=int,
        default=None,
        help="expert and tree episodes to evaluate and plot (default: the extract's "
        "--n-eval-episodes)",
    )
    rp.add_argument(
        "--seed",
        type=int,
        default=None,
        help="seed whose evaluation and test-set streams to use (default: the extract's --seed)",
    )
    rp.set_defaults(func=cmd_report)

    tr = sub.add_parser(
        "train-expert",
        parents=[compiling],
        help="train a DQN expert (reproduces a zoo expert with its seed)",
        description=(
            "Train a double-DQN expert with the zoo's configuration for --env, evaluate it over "
            "100 episodes, and write FILE (.msgpack parameters) and its .json metadata beside "
            "it. With the zoo's seed (the default) this reproduces the shipped expert."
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

    sw = sub.add_parser(
        "sweep",
        parents=[compiling],
        help="run a grid of extractions into a resumable store, then print the paper's tables",
        description=(
            "Run every configuration of a grid (a preset or a TOML file) into DIR/runs.jsonl, one "
            "durable row per finished run. Running the same command again skips what is "
            "finished, so a killed sweep resumes where it stopped. Then writes and prints the "
            "tables (see `gailjax tables`). GAIL runs that share an environment, a depth and "
            "access_to_expert advance in lockstep, --group-size at a time; groups run in "
            "--workers processes."
        ),
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    which = sw.add_mutually_exclusive_group(required=True)
    which.add_argument("--preset", choices=["paper", "smoke"], help="a built-in grid")
    which.add_argument("--grid", type=Path, help="a TOML grid file (see gailjax/sweep/config.py)")
    sw.add_argument("--out", type=Path, required=True, help="the store's folder (DIR)")
    sw.add_argument(
        "--workers",
        type=int,
        default=os.cpu_count() or 1,
        help="worker processes, one compute thread each (1: run in this process)",
    )
    sw.add_argument("--group-size", type=int, default=16, help="GAIL runs per lockstep group")
    sw.add_argument(
        "--sequential",
        action="store_true",
        help="the reference runner: one configuration at a time (same results, slower)",
    )
    sw.set_defaults(func=cmd_sweep)

    tb = sub.add_parser(
        "tables",
        help="rebuild the paper's tables from a sweep's store",
        description=(
            "From DIR/runs.jsonl: per environment, the paper's Tables 8-10 (columns A-O, sorted "
            "by GAIL reward then GAIL fidelity), and the comparison of algorithms (mean and 95%% "
            "interval over runs); written as Markdown and CSV into DIR/tables/ and printed."
        ),
    )
    tb.add_argument("dir", type=Path, metavar="DIR", help="a folder written by `gailjax sweep`")
    tb.set_defaults(func=cmd_tables)

    ls = sub.add_parser(
        "envs", help="list the built-in environments, their features, actions and zoo experts"
    )
    ls.set_defaults(func=cmd_envs)
    return parser


def cmd_sweep(args) -> int:
    from gailjax.sweep import Store
    from gailjax.sweep.config import grid_from_file, preset
    from gailjax.sweep.runner import run_grid

    specs, settings = preset(args.preset) if args.preset else grid_from_file(args.grid)
    prepare_output_folder(args.out)
    store = Store(args.out)
    done = len(store.finished_keys() & {s.key for s in specs})
    _say(f"sweep: {len(specs)} runs, {done} already finished in {store.path}")
    if args.workers < 1:
        raise GailjaxError(f"--workers: expected >= 1, got {args.workers}")
    if args.group_size < 1:
        raise GailjaxError(f"--group-size: expected >= 1, got {args.group_size}")
    ran = run_grid(
        specs,
        store,
        n_eval_episodes=settings["n_eval_episodes"],
        workers=args.workers,
        group_size=args.group_size,
        lockstep=not args.sequential,
        **settings["gail"],
    )
    _say(f"sweep: ran {ran} runs")
    return cmd_tables(argparse.Namespace(dir=args.out))


def cmd_tables(args) -> int:
    from gailjax.sweep import Store, comparison_table, paper_table
    from gailjax.sweep.runner import check_protocol
    from gailjax.sweep.tables import to_csv, to_markdown

    store = Store(args.dir)
    for message in store.bad_lines():
        _say(f"warning: {message}; skipped (the next sweep into {args.dir} quarantines it)")
    check_protocol(store)
    rows = store.rows()
    if not rows:
        raise GailjaxError(f"DIR: no finished runs in {Store(args.dir).path}")
    out = args.dir / "tables"
    out.mkdir(parents=True, exist_ok=True)
    envs_seen = sorted({r["config"]["env"] for r in rows})
    tables = {f"paper_{env}": paper_table(rows, env) for env in envs_seen}
    tables["comparison"] = comparison_table(rows)
    for name, table in tables.items():
        write_atomic(out / f"{name}.md", to_markdown(table).encode())
        write_atomic(out / f"{name}.csv", to_csv(table).encode())
        print(f"\n## {name}\n")
        print(to_markdown(table), end="")
    print(f"\nwrote {len(tables)} tables (Markdown and CSV) into {out}")
    return 0


def cmd_train_expert(args) -> int:
    from gailjax.experts import zoo

    if args.out.suffix != ".msgpack":
        raise GailjaxError(f"--out: expert files end in .msgpack, got {str(args.out)!r}")
    overrides = {}
    if args.total_steps is not None:
        if args.total_steps < 1:
            raise GailjaxError(f"--total-steps: expected >= 1, got {args.total_steps}")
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
    from gailjax import envs, protocol, trees
    from gailjax.experts.zoo import resolve_expert
    from gailjax.provenance import versions

    if args.seed < 0 or args.seed >= 2**32:
        raise GailjaxError(f"--seed: expected an integer in [0, 2**32), got {args.seed}")
    if args.depth < 1:
        raise GailjaxError(f"--depth: a tree needs depth >= 1, got {args.depth}")
    if args.n_expert_episodes is None:
        args.n_expert_episodes = 10 if args.algo == "bc" else 1
    flags = ["n_expert_episodes", "n_eval_episodes"]
    if args.algo == "gail":
        flags += ["epochs", "disc_steps", "n_extra_episodes", "selection_episodes"]
    if args.algo in ("dagger", "viper", "aggrevate"):
        flags += [
            "iterations",
            "episodes_per_iteration",
            "selection_episodes",
            "sample_budget",
            "n_rollins",
        ]
    for flag in flags:
        if getattr(args, flag) < 1:
            raise GailjaxError(
                f"--{flag.replace('_', '-')}: expected >= 1, got {getattr(args, flag)}"
            )
    out = args.out or Path("runs") / f"{args.env}-{args.algo}-depth{args.depth}-seed{args.seed}"
    prepare_output_folder(out)  # before the work, not after it
    env = envs.make(args.env)
    expert = resolve_expert(args.expert, env)

    started = time.perf_counter()
    _say(f"extracting a depth-{args.depth} tree from the {expert.name} with {args.algo} ...")
    extraction = _run_algorithm(args, env, expert)
    _say(f"evaluating over {args.n_eval_episodes} episodes ...")
    # the protocol's evaluation and test-set streams of --seed: no episode the algorithm
    # trained or selected on is measured on
    evaluated = protocol.evaluate_tree(
        env, expert, extraction, seed=args.seed, n_episodes=args.n_eval_episodes
    )
    record = evaluated.record
    elapsed = time.perf_counter() - started

    rules = trees.rules(extraction.arrays, env.feature_names, env.action_names)
    print()
    print(
        f"Decision tree ({args.algo}, depth <= {args.depth}, "
        f"{extraction.arrays.n_leaves} leaves) for {env.name}:"
    )
    print(_indent(rules))
    print()
    print(f"reward (tree)            {record.reward}")
    print(f"reward (expert)          {record.expert_reward}")
    print(
        f"fidelity, expert states  {record.fidelity_expert_states:.2%} "
        f"({record.n_test_pairs} pairs of {record.n_test_episodes} expert test episodes)"
    )
    if record.fidelity_shifted_pairs is not None:
        print(
            f"fidelity, shifted pairs  {record.fidelity_shifted_pairs:.2%} (on the test set's "
            "(s_t+1, a_t) pairs, as the original code measured it)"
        )
    print(f"fidelity, tree's states  {record.fidelity_own_states:.2%}")
    print(
        f"trajectory similarity    {record.trajectory_similarity:.4g} (mean per-feature "
        "Wasserstein-1 distance, expert vs tree states; 0 = same)"
    )
    print(f"expert pairs (final)     {extraction.n_expert_pairs}")
    if extraction.algorithm != "bc":
        chosen = extraction.config["selected"]
        trail = ", ".join(f"{c.label}: {c.reward.mean:.1f}" for c in extraction.candidates)
        print(f"selected tree            {chosen} (selection returns: {trail})")

    out.mkdir(parents=True, exist_ok=True)
    refinement = _refine(args, env, expert, extraction, evaluated, out) if args.refine else None
    results = {
        "env": env.name,
        "algorithm": args.algo,
        "expert": {"spec": args.expert, "name": expert.name},
        "config": extraction.config,
        "evaluation": {"seed": args.seed, "n_episodes": args.n_eval_episodes},
        "metrics": record.to_dict(),
        "n_expert_pairs": extraction.n_expert_pairs,
        "candidates": [
            {"label": c.label, "reward": None if c.reward is None else c.reward.to_dict()}
            for c in extraction.candidates
        ],
        "history": list(extraction.history),
        "n_leaves": extraction.arrays.n_leaves,
        "feature_names": list(env.feature_names),
        "action_names": list(env.action_names),
        "rules": rules,
        "seconds": elapsed,
        "versions": versions(),
    }
    if refinement is not None:
        results["refinement"] = refinement
    write_atomic(out / "results.json", json.dumps(results, indent=2).encode())
    write_atomic(out / "tree.json", json.dumps(trees.tree_to_json(extraction.tree)).encode())
    write_atomic(out / "tree.pkl", pickle.dumps(extraction.tree))
    write_atomic(out / "rules.txt", (rules + "\n").encode())
    print(
        f"\nwrote {out}/results.json, tree.json, tree.pkl (scikit-learn) and rules.txt in "
        f"{elapsed:.1f} s"
    )
    if args.report:
        _write_report(results, extraction.tree, expert, out / "report", evaluated)
    return 0


def cmd_report(args) -> int:
    from gailjax import envs, protocol
    from gailjax.experts.zoo import resolve_expert

    results_path = args.results_dir / "results.json"
    if not results_path.exists():
        raise GailjaxFileNotFoundError(
            f"RESULTS_DIR: {results_path} not found; point at an output folder of `gailjax extract`"
        )
    results = read_json(results_path, "RESULTS_DIR")
    missing = [
        k for k in ("env", "algorithm", "expert", "config", "evaluation") if k not in results
    ]
    if not isinstance(results, dict) or missing:
        raise GailjaxError(
            f"RESULTS_DIR: {results_path} has no {missing or 'fields'}; it was not written by "
            "this version's `gailjax extract` (run the extract again)"
        )
    tree = _read_tree(args.results_dir, args.trust_pickle)
    env = envs.make(results["env"])
    expert = resolve_expert(results["expert"]["spec"], env)
    evaluation = dict(results["evaluation"])
    if args.n_episodes is not None:
        if args.n_episodes < 1:
            raise GailjaxError(f"--n-episodes: expected >= 1, got {args.n_episodes}")
        evaluation["n_episodes"] = args.n_episodes
    if args.seed is not None:
        evaluation["seed"] = protocol.check_seed(args.seed)
    results = {**results, "evaluation": evaluation}
    _say(f"evaluating over {evaluation['n_episodes']} episodes ...")
    # the same protocol call as the extract's: with its seed and episodes, the same numbers
    evaluated = protocol.evaluate_tree(
        env,
        expert,
        tree,
        seed=evaluation["seed"],
        n_episodes=evaluation["n_episodes"],
        pairing=results["config"].get("pairing", "state"),
    )
    out = prepare_output_folder(args.out or args.results_dir / "report")
    _write_report(results, tree, expert, out, evaluated)
    return 0


def _read_tree(folder: Path, trust_pickle: bool):
    """The tree of an extract's folder: tree.json (plain data), or with ``--trust-pickle`` a
    tree.pkl (a pickle runs code while it loads: only for files you trust)."""
    from sklearn.tree import DecisionTreeClassifier

    from gailjax import trees

    json_path, pickle_path = folder / "tree.json", folder / "tree.pkl"
    if json_path.exists():
        return trees.tree_from_json(read_json(json_path, "RESULTS_DIR"), source=str(json_path))
    if not pickle_path.exists():
        raise GailjaxFileNotFoundError(
            f"RESULTS_DIR: neither {json_path} nor {pickle_path} found; point at an output "
            "folder of `gailjax extract`"
        )
    if not trust_pickle:
        raise GailjaxError(
            f"RESULTS_DIR: {folder} has a tree.pkl but no tree.json. Reading a pickle runs any "
            "code it contains; pass --trust-pickle only if you trust whoever wrote the file, or "
            "run the extract again (it writes tree.json)"
        )
    _say(f"warning: unpickling {pickle_path} (--trust-pickle): it can run code")
    try:
        tree = pickle.loads(pickle_path.read_bytes())
    except Exception as err:  # a damaged pickle fails in many ways
        raise GailjaxError(f"RESULTS_DIR: cannot read {pickle_path} ({err})") from err
    if not isinstance(tree, DecisionTreeClassifier) or not hasattr(tree, "tree_"):
        raise GailjaxError(f"RESULTS_DIR: {pickle_path} does not hold a fitted tree")
    return tree


def _write_report(results: dict, tree, expert, out: Path, evaluated) -> None:
    """The one report path of `extract --report` and `report`: an evaluation made by the
    protocol, written out (the report evaluates nothing itself)."""
    from gailjax.report import write_report_for_tree

    page = write_report_for_tree(
        tree,
        results["env"],
        expert,
        {
            "expert_spec": results["expert"]["spec"],
            **results["config"],
            "evaluation_seed": results["evaluation"]["seed"],
        },
        out,
        evaluated,
        algorithm=results["algorithm"],
    )
    print(f"wrote the report to {out}/ (open {page})")


def _refine(args, env, expert, extraction, evaluated, out: Path) -> dict:
    """``--refine``: refine the extracted tree, print before/after, write the refined tree."""
    from gailjax import refinement, trees

    _say("refining the thresholds for return ...")
    started = time.perf_counter()
    refined = refinement.refine(
        env,
        extraction,
        expert,
        seed=args.seed,
        n_eval_episodes=args.n_eval_episodes,
        test_set=evaluated.test_set,  # the extract's own: "before" repeats its record
    )
    seconds = time.perf_counter() - started
    rules = trees.rules(refined.arrays, env.feature_names, env.action_names)
    print(f"\nRefined tree (same structure, {seconds:.1f} s):")
    print(_indent(rules))
    for label, record in (("before", refined.before), ("after", refined.after)):
        print(
            f"refinement {label:<7}       reward {record.reward.mean:.2f} +- "
            f"{record.reward.std:.2f}, fidelity expert states {record.fidelity_expert_states:.2%}"
            f", tree's states {record.fidelity_own_states:.2%}"
        )
    print(f"refinement chose         {refined.selected}")
    write_atomic(out / "refined_tree.json", json.dumps(trees.tree_to_json(refined.tree)).encode())
    write_atomic(out / "refined_rules.txt", (rules + "\n").encode())
    return {
        "config": refined.config,
        "selected": refined.selected,
        "selection_returns": refined.selection_returns,
        "before": refined.before.to_dict(),
        "after": refined.after.to_dict(),
        "rules": rules,
        "history": list(refined.history),
        "seconds": seconds,
    }


def _run_algorithm(args, env, expert):
    from gailjax import algorithms

    if args.algo == "bc":
        return algorithms.behavioural_cloning(
            env,
            expert,
            depth=args.depth,
            n_expert_episodes=args.n_expert_episodes,
            ccp_alpha=args.ccp_alpha,
            pairing=args.pairing,
            seed=args.seed,
            split=args.split,
        )
    if args.algo == "gail" and args.split != "axis":
        raise GailjaxError("--split oblique: not available for gail yet; use bc, dagger or viper")
    family = dict(
        split=args.split,
        depth=args.depth,
        iterations=args.iterations,
        ccp_alpha=args.ccp_alpha,
        n_eval_episodes=args.selection_episodes,
        seed=args.seed,
    )
    schedule = dict(beta_schedule_name=args.beta_schedule, beta=args.beta, decay=args.decay)
    if args.algo == "dagger":
        return algorithms.dagger(
            env, expert, n_episodes=args.episodes_per_iteration, **schedule, **family
        )
    if args.algo == "viper":
        return algorithms.viper(
            env,
            expert,
            n_batch=args.episodes_per_iteration,
            sample_budget=args.sample_budget,
            **family,
        )
    if args.algo == "aggrevate":
        return algorithms.aggrevate(env, expert, n_rollins=args.n_rollins, **schedule, **family)
    every = args.all_options
    config = algorithms.GAILConfig(
        depth=args.depth,
        epochs=args.epochs,
        disc_steps=args.disc_steps,
        n_expert_episodes=args.n_expert_episodes,
        n_extra_episodes=args.n_extra_episodes,
        n_eval_episodes=args.selection_episodes,
        own_generator_trajectories=every or args.own_generator_trajectories,
        access_to_expert=every or args.access_to_expert,
        sample_with_cost=every or args.sample_with_cost,
        discriminate_with_cost=every or args.discriminate_with_cost,
        cost=args.cost,
        pairing=args.pairing,
        ccp_alpha=args.ccp_alpha,
        early_stop=not args.no_early_stop,
    )
    return algorithms.gail(env, expert, config, seed=args.seed)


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
    from gailjax import cache

    if getattr(args, "no_cache", False):
        cache.disable_for_children()
    cache.enable()  # before the first compilation: every later command reuses this one's
    try:
        code = args.func(args)
        message = cache.warning()
        if message:
            _say(f"warning: {message}")
        return code
    except GailjaxError as err:  # gailjax's own checks; anything else is a bug: a traceback
        print(f"gailjax {args.command}: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
