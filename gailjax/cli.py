"""The ``gailjax`` command line: ``gailjax extract`` (the main job), ``gailjax report``,
``gailjax train-expert`` and ``gailjax envs``."""

from __future__ import annotations

import argparse
import atexit
import dataclasses
import errno
import os
import sys
import threading
from pathlib import Path

from gailjax import __version__
from gailjax.checks import MAX_TRAINING_STEPS, check_count, check_episodes, check_seed
from gailjax.errors import GailjaxError, GailjaxSettingError
from gailjax.files import prepare_output_file, prepare_output_folder, write_atomic
from gailjax.settings import ALGORITHM_INFO, ALL_ENV_NAMES, EXPORT_FORMATS, FLAG_FIELDS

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


INTERRUPTED = 130  # the exit code of a command ended by Ctrl-C (128 + SIGINT), as shells use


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

    _add_extract(sub, compiling)
    _add_report(sub, compiling)
    _add_train_expert(sub, compiling)
    _add_sweep(sub, compiling)
    _add_tables(sub)
    _add_export(sub)
    _add_envs(sub)
    return parser


def _add_extract(sub, compiling) -> None:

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
    ex.add_argument(
        "--env",
        default="CartPole-v1",
        metavar="ENV",
        help=(
            f"environment: {', '.join(ALL_ENV_NAMES)}, any gymnax id (Catch-bsuite, "
            "Breakout-MinAtar, ...; gymnax:ID), or any gymnasium id (LunarLander-v3; "
            "gymnasium:ID steps a JAX-native one on the host too)"
        ),
    )
    ex.add_argument(
        "--expert",
        default="zoo",
        metavar="zoo|controller|FILE|sb3:FILE.zip",
        help=(
            "the policy to explain: 'zoo' is the shipped DQN expert, 'controller' the built-in "
            "closed-form controller, FILE a .msgpack expert written by `gailjax train-expert`, "
            "sb3:FILE.zip a Stable-Baselines3 DQN, QR-DQN, PPO or A2C MlpPolicy model (read "
            "without PyTorch)"
        ),
    )
    ex.add_argument(
        "--vecnormalize",
        type=Path,
        default=None,
        metavar="FILE",
        help="with --expert sb3:...: the VecNormalize statistics (vecnormalize.pkl) the model "
        "was trained with, applied to its observations",
    )
    ex.add_argument(
        "--algo",
        default="bc",
        choices=list(ALGORITHM_INFO),
        help="extraction algorithm: "
        + ", ".join(f"{a.name} ({a.label}, {a.title})" for a in ALGORITHM_INFO.values()),
    )
    ex.add_argument("--seed", type=int, default=0, help="random seed (same seed, same tree)")
    ex.add_argument(
        "--n-eval-episodes",
        type=int,
        default=100,
        help="final evaluation: the tree's episodes for its reward (fresh, from the protocol's "
        "evaluation stream of --seed), and the expert episodes of the fidelity test set (its "
        "test-set stream)",
    )
    ex.add_argument(
        "--tolerance",
        type=float,
        default=None,
        help="continuous actions (Pendulum-v1, MountainCarContinuous-v0): fidelity counts the "
        "states where the tree's action is within this fraction of the action range of the "
        "expert's (default: 0.1)",
    )
    ex.add_argument(
        "--out",
        type=Path,
        default=None,
        help="output folder (default: runs/<env>-<algo>-depth<D>-seed<S>)",
    )
    add_config_flags(ex)
    ex.add_argument(
        "--report",
        action="store_true",
        help="also write the insight report (rules with per-leaf statistics, tree diagram, "
        "state-action and trajectory plots, report.md, self-contained report.html) into "
        "--out/report, as `gailjax report --out` would",
    )
    ex.add_argument(
        "--refine",
        action="store_true",
        help="then refine the tree's thresholds for return (gailjax.refine: an evolution "
        "strategy on training episodes, chosen on selection episodes); prints reward and "
        "fidelity before and after; the refined tree is the result (tree.json, rules.txt, the "
        "report, export), the one before it unrefined_tree.json and unrefined_rules.txt",
    )
    ex.set_defaults(func=cmd_extract)


def _add_report(sub, compiling) -> None:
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


def _add_train_expert(sub, compiling) -> None:

    tr = sub.add_parser(
        "train-expert",
        parents=[compiling],
        help="train a DQN (discrete) or TD3 (continuous) expert; reproduces a zoo expert",
        description=(
            "Train a double-DQN expert (discrete actions) or a TD3 expert (continuous actions: "
            "Pendulum-v1, MountainCarContinuous-v0) with the zoo's configuration for --env, "
            "evaluate it over "
            "100 episodes, and write FILE (.msgpack parameters) and its .json metadata beside "
            "it. With the zoo's seed (the default) this reproduces the shipped expert."
        ),
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    tr.add_argument("--env", default="CartPole-v1", choices=ALL_ENV_NAMES, help="environment")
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


def _add_sweep(sub, compiling) -> None:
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
            "--workers processes (--engine local) or as Ray tasks (--engine ray: a local Ray "
            "instance of --workers CPUs, or the cluster at --address). A group that raises is "
            "recorded in DIR/errors.jsonl and the sweep goes on; the command then exits with "
            "status 1, and running it again retries the failed runs."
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
        help="worker processes, each on one CPU (1: run in this process)",
    )
    sw.add_argument("--group-size", type=int, default=16, help="GAIL runs per lockstep group")
    sw.add_argument(
        "--engine",
        choices=["local", "ray"],
        default="local",
        help='where groups run: local worker processes, or Ray (pip install "gailjax[ray]")',
    )
    sw.add_argument(
        "--address",
        default=None,
        help="--engine ray: the Ray cluster to join (auto, HOST:PORT or ray://HOST:PORT); "
        "default: start a local Ray instance for this sweep",
    )
    sw.add_argument(
        "--sequential",
        action="store_true",
        help="the reference runner: one configuration at a time (same results, slower)",
    )
    sw.set_defaults(func=cmd_sweep)


def _add_tables(sub) -> None:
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


def _add_export(sub) -> None:
    parser = sub.add_parser(
        "export",
        help="write an extracted tree as dependency-free Python, C or JSON",
        description=(
            "Write the tree of RESULTS_DIR (an output folder of `gailjax extract`; its tree.json "
            "is read, no pickle) as a dependency-free Python function `def policy(obs) -> int`, "
            "a C function `int policy(const float *obs)`, or JSON (features, thresholds, "
            "leaves, action names). All three decide exactly as the scikit-learn tree."
        ),
    )
    parser.add_argument(
        "results_dir",
        type=Path,
        metavar="RESULTS_DIR",
        help="an output folder of `gailjax extract` (or its tree.json)",
    )
    parser.add_argument(
        "--format",
        choices=list(EXPORT_FORMATS),
        default="python",
        help="what to write (default: python)",
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=None,
        help="output file (default: RESULTS_DIR/policy.py, policy.c or policy.json)",
    )
    parser.add_argument(
        "--name",
        default="policy",
        help="the function's name in the python and c formats (default: policy)",
    )
    parser.set_defaults(func=cmd_export)


def cmd_export(args) -> int:
    from gailjax import commands

    return commands.export_tree(args)


def _add_envs(sub) -> None:
    ls = sub.add_parser(
        "envs", help="list the built-in environments, their features, actions and zoo experts"
    )
    ls.set_defaults(func=cmd_envs)


# --- flags from the algorithms' configs -----------------------------------------------------------


def config_fields() -> dict[str, list]:
    """Every CLI field of every algorithm's config: ``name -> [(algorithm, field), ...]``."""
    fields: dict[str, list] = {}
    for a in ALGORITHM_INFO.values():
        for f in dataclasses.fields(a.config):
            if f.metadata.get("cli", True):
                fields.setdefault(f.name, []).append((a.name, f))
    return fields


def _group_title(names) -> str:
    if len(names) == len(ALGORITHM_INFO):
        return "tree options (every --algo)"
    return f"{' / '.join(ALGORITHM_INFO[n].label for n in names)} options"


def add_config_flags(parser: argparse.ArgumentParser) -> None:
    """One flag per config field (``depth`` -> ``--depth``), grouped by the algorithms that
    have it, with the help, choices and default(s) the config declares: each default lives in
    its config, and a flag not given leaves the config's default."""
    groups: dict[tuple, argparse._ArgumentGroup] = {}
    for name, owners in config_fields().items():
        names = tuple(a for a, _ in owners)
        if names not in groups:
            groups[names] = parser.add_argument_group(_group_title(names))
        f = owners[0][1]
        defaults = {a: field.default for a, field in owners}
        if len(set(map(repr, defaults.values()))) == 1:
            shown = f"default: {f.default}"
        else:
            shown = "default: " + ", ".join(f"{a} {d}" for a, d in defaults.items())
        kwargs = dict(help=f"{f.metadata['help']} ({shown})", default=argparse.SUPPRESS)
        if isinstance(f.default, bool):
            kwargs["action"] = argparse.BooleanOptionalAction
        else:
            kwargs["type"] = type(f.default)
            if f.metadata.get("choices"):
                kwargs["choices"] = f.metadata["choices"]
        groups[names].add_argument(f"--{name.replace('_', '-')}", **kwargs)
        if name == "discriminate_with_cost":
            groups[names].add_argument(
                "--all-options",
                action="store_true",
                help="all four GAIL options above (the paper's best configuration)",
            )


def config_from_args(args):
    """``(Algorithm, config)`` for ``--algo`` from the config flags given. A bad value is an
    error naming the flag; a flag of another algorithm is ignored with a warning."""
    from gailjax.job import resolve

    found = ALGORITHM_INFO[args.algo]
    own = {f.name for f in dataclasses.fields(found.config)}
    given = {name for name in config_fields() if name in vars(args)}
    foreign = sorted(given - own)
    if args.all_options and args.algo != "gail":
        foreign.insert(0, "all_options")
    if foreign:
        flags = ", ".join(f"--{n.replace('_', '-')}" for n in foreign)
        _say(f"warning: {flags}: not a setting of --algo {args.algo}; ignored (see --help)")
    settings = {name: getattr(args, name) for name in given if name in own}
    if args.all_options:
        settings.update(dict.fromkeys(FLAG_FIELDS, True))
    try:
        return resolve(found.name, None, settings)
    except GailjaxSettingError as err:
        raise GailjaxError(f"--{err.name.replace('_', '-')}: {err.reason}") from None


def cmd_sweep(args) -> int:
    from gailjax.sweep import Store
    from gailjax.sweep.config import grid_from_file, preset
    from gailjax.sweep.runner import run_grid
    from gailjax.sweep.store import check_settings
    from gailjax.sweep.tasks import sweep_settings

    specs, settings = preset(args.preset) if args.preset else grid_from_file(args.grid)
    prepare_output_folder(args.out)
    store = Store(args.out)
    # rows made with other settings are refused, not counted as finished (run_grid checks
    # again, under the folder's lock)
    check_settings(store, sweep_settings(settings["n_eval_episodes"], settings["gail"]))
    keys = {s.key for s in specs}
    done = len(store.finished_keys() & keys)
    _say(f"sweep: {len(specs)} runs, {done} already finished in {store.path}")
    if args.workers < 1:
        raise GailjaxError(f"--workers: expected >= 1, got {args.workers}")
    if args.group_size < 1:
        raise GailjaxError(f"--group-size: expected >= 1, got {args.group_size}")
    if args.address is not None and args.engine != "ray":
        raise GailjaxError("--address: only with --engine ray")
    try:
        ran = run_grid(
            specs,
            store,
            n_eval_episodes=settings["n_eval_episodes"],
            workers=args.workers,
            group_size=args.group_size,
            lockstep=not args.sequential,
            engine=args.engine,
            address=args.address,
            **settings["gail"],
        )
    except KeyboardInterrupt:  # Ctrl-C: every finished run is in the store, durably
        stored = len(store.finished_keys() & keys)
        _say(
            f"gailjax sweep: interrupted; {stored} of {len(specs)} runs stored in "
            f"{store.path}, run the same command to resume"
        )
        return INTERRUPTED
    _say(f"sweep: ran {ran} runs")
    others = len(store.finished_keys() - keys)
    if others:
        _say(
            f"sweep: the tables also hold {others} rows of {store.path} that are not runs of "
            "this grid (another grid swept into this folder, with the same settings)"
        )
    failed = store.failed().keys() & keys
    code = cmd_tables(argparse.Namespace(dir=args.out)) if store.rows() else 0
    if failed:
        _say(
            f"sweep: {len(failed)} runs failed (their errors and tracebacks: "
            f"{store.errors_path}); run the same command again to retry them"
        )
        return 1
    return code


def cmd_tables(args) -> int:
    from gailjax.sweep import Store, comparison_table, paper_table
    from gailjax.sweep.store import check_protocol, check_same_settings
    from gailjax.sweep.tables import check_rows, to_csv, to_markdown

    store = Store(args.dir)
    for message in store.bad_lines():
        _say(f"warning: {message}; skipped (the next sweep into {args.dir} quarantines it)")
    check_protocol(store)
    rows = check_rows(store.numbered_rows(), store.path)
    check_same_settings(store.path, rows)
    failed = store.failed()
    if failed:
        _say(
            f"tables: {len(failed)} runs failed and have no row (see {store.errors_path}); "
            "the tables leave them out"
        )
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

    if args.seed is not None:
        check_seed(args.seed, "--seed")  # as extract's: before the work
    if args.out.suffix != ".msgpack":
        raise GailjaxError(f"--out: expert files end in .msgpack, got {str(args.out)!r}")
    overrides = {}
    if args.total_steps is not None:
        overrides["total_steps"] = check_count(
            args.total_steps, "--total-steps", MAX_TRAINING_STEPS, "environment steps"
        )
    prepare_output_file(args.out)  # before the training, not after it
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

    for name in envs.ALL_ENV_NAMES:
        spec = envs.make(name)
        print(f"{name}  (episodes up to {spec.max_steps} steps)")
        print(f"  features: {', '.join(spec.feature_names)}")
        print(f"  actions:  {spec.action_space.describe()}")
        path = zoo.zoo_path(name)
        if path.exists():
            meta = zoo.read_metadata(path)
            ev = meta["evaluation"]
            kind = "TD3" if meta["format"] == zoo.TD3_FORMAT else "DQN"
            print(
                f"  zoo expert: {kind}, return {ev['mean']:.2f} +- {ev['std']:.2f} over "
                f"{ev['n_episodes']} episodes"
            )
    for name, file in zoo.SB3_ZOO.items():
        spec = envs.make(name)
        record = zoo.sb3_record(name)["score"]
        print(f"{name}  (stepped on the host; episodes up to {spec.max_steps} steps)")
        print(f"  features: {', '.join(spec.feature_names)}")
        print(f"  actions:  {spec.action_space.describe()}")
        print(
            f"  zoo expert: SB3 PPO ({file}), return {record['mean']:.2f} +- {record['std']:.2f} "
            f"over {record['episodes']} gymnasium episodes"
        )
    print(
        "\nAlso: any gymnax id (gymnax.registered_envs; features x0, x1, ...) and any "
        "registered gymnasium id (LunarLander-v3, ...), stepped on the host; "
        "'gymnasium:CartPole-v1' steps a JAX-native one on the host."
    )
    return 0


def _extract_env(args):
    """--env as an environment, checked before any work (and --refine's need of a JAX one)."""
    from gailjax import envs
    from gailjax.host import JAX_ONLY, require_jax

    env = envs.make(args.env)
    if args.algo in JAX_ONLY:
        require_jax(env, args.algo, JAX_ONLY[args.algo])
    if args.refine:
        require_jax(env, "--refine", JAX_ONLY["refine"], "extract without --refine")
    return env


def cmd_extract(args) -> int:
    from gailjax import job

    check_seed(args.seed, "--seed")
    check_episodes(args.n_eval_episodes, "--n-eval-episodes")
    found, config = config_from_args(args)
    env = _extract_env(args)
    out = args.out or job.default_folder(args.env, found, config.depth, args.seed)
    prepare_output_folder(out)  # before the work, not after it
    _say(f"extracting a depth-{config.depth} tree with {args.algo} (expert: {args.expert}) ...")
    result = job.extract(
        env,
        args.expert,
        config,
        seed=args.seed,
        n_eval_episodes=args.n_eval_episodes,
        vecnormalize=args.vecnormalize,
        tolerance=args.tolerance,
    )
    _print_result(result)
    extra, unrefined = None, None
    if args.refine:  # what the user asked for is the result: the refined tree
        unrefined = result
        refinement, result = _refine(args, result)
        extra = {"refinement": refinement}
    job.save(result, out, extra=extra, unrefined=unrefined)
    also = " (the tree before refinement: unrefined_tree.json, unrefined_rules.txt)"
    print(
        f"\nwrote {out}/results.json, tree.json, tree.pkl (scikit-learn) and rules.txt"
        f"{also if unrefined else ''} in {result.seconds:.1f} s"
    )
    if args.report:
        _write_report(
            result.to_dict(),
            result.extraction.tree,
            result.expert,
            out / "report",
            result.evaluated,
            unrefined=(unrefined.extraction.tree, extra["refinement"]) if unrefined else None,
        )
    return 0


# how each fidelity definition reads in the printed result (gailjax.metrics.FIDELITY_DEFINITIONS)
_DEFINITION_LINES = {
    "exact": "the tree's action equals the expert's",
    "tolerance": "the tree's action within {tolerance:g} x the action range of the expert's "
    "(every action dimension)",
}


def _print_result(result) -> None:
    ex, record = result.extraction, result.record
    print()
    print(
        f"Decision tree ({ex.algorithm}, depth <= {ex.config['depth']}, "
        f"{ex.arrays.n_leaves} leaves) for {result.env.name}, from the {result.expert.name}:"
    )
    print(_indent(result.rules))
    print()
    print(f"reward (tree)            {record.reward}")
    print(f"reward (expert)          {record.expert_reward}")
    definition = _DEFINITION_LINES[record.fidelity_definition]
    print(f"fidelity definition      {definition.format(tolerance=record.fidelity_tolerance)}")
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
    if record.mean_abs_error_expert_states is not None:  # measured where the space has it
        print(
            f"mean |action error|      {record.mean_abs_error_expert_states:.4g} on expert states, "
            f"{record.mean_abs_error_own_states:.4g} on the tree's states"
        )
        print(
            f"R^2 of the actions       {record.r2_expert_states:.3f} on expert states, "
            f"{record.r2_own_states:.3f} on the tree's states"
        )
    print(
        f"trajectory similarity    {record.trajectory_similarity:.4g} (mean per-feature "
        "Wasserstein-1 distance, expert vs tree states; 0 = same)"
    )
    print(f"expert pairs (final)     {ex.n_expert_pairs}")
    print(f"pruning                  {_pruning_line(ex.config)}")
    if ex.algorithm != "bc":
        trail = ", ".join(f"{c.label}: {c.reward.mean:.1f}" for c in ex.candidates)
        print(f"selected tree            {ex.config['selected']} (selection returns: {trail})")


def _pruning_line(config: dict) -> str:
    """``ccp_alpha auto -> 0.0042 (of 4 prunings scored ...)`` or ``ccp_alpha 0.013``."""
    chosen = config.get("ccp_alpha_chosen")
    if config.get("ccp_alpha") != "auto":
        return f"ccp_alpha {config.get('ccp_alpha')}"
    line = f"ccp_alpha auto -> {chosen:.4g}"
    found = config.get("pruning_candidates") or []
    if found:
        line += (
            f" (of {len(found)} prunings of its fit, scored on "
            f"{config.get('pruning_episodes')} selection episodes: "
            + ", ".join(
                f"{c['n_leaves']} {'leaf' if c['n_leaves'] == 1 else 'leaves'} {c['reward']:.1f}"
                for c in found
            )
            + ")"
        )
    return line


def cmd_report(args) -> int:
    from gailjax import envs, job, protocol

    results = job.load_results(args.results_dir)
    where = args.results_dir / "results.json"
    if not isinstance(results["evaluation"], dict):
        raise GailjaxError(f"RESULTS_DIR: evaluation in {where} is not a table of settings")
    if args.n_episodes is not None:
        check_episodes(args.n_episodes, "--n-episodes")
    else:  # the extract's count, from a file anyone may have written: checked before the work
        check_episodes(
            results["evaluation"].get("n_episodes"),
            f"RESULTS_DIR: evaluation.n_episodes in {where}",
        )
    if args.trust_pickle and not (args.results_dir / "tree.json").exists():
        pickled = args.results_dir / "tree.pkl"
        _say(f"warning: unpickling {pickled} (--trust-pickle): it can run code")
    tree = job.read_tree(args.results_dir, args.trust_pickle)
    env = envs.make(results["env"])
    # a tree from a shared folder acts in the env's actions, or is refused before any work
    read = "tree.json" if (args.results_dir / "tree.json").exists() else "tree.pkl"
    env.action_space.check_tree(tree, env.name, source=str(args.results_dir / read))
    expert = job.expert_of(results, env)
    evaluation = dict(results["evaluation"])
    if args.n_episodes is not None:
        evaluation["n_episodes"] = check_episodes(args.n_episodes, "--n-episodes")
    if args.seed is not None:
        evaluation["seed"] = check_seed(args.seed, "--seed")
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
        tolerance=evaluation.get("tolerance"),
    )
    out = prepare_output_folder(args.out or args.results_dir / "report")
    _write_report(results, tree, expert, out, evaluated, unrefined=_unrefined(args, results))
    return 0


def _unrefined(args, results: dict):
    """A refined folder's tree before refinement and the refinement's record (``None`` for a
    folder without unrefined_tree.json), read as data like tree.json."""
    from gailjax import trees
    from gailjax.files import read_json

    path = args.results_dir / "unrefined_tree.json"
    if not path.exists() or not isinstance(results.get("refinement"), dict):
        return None
    tree = trees.tree_from_json(read_json(path, "RESULTS_DIR"), source=str(path))
    return tree, results["refinement"]


def _write_report(results: dict, tree, expert, out: Path, evaluated, unrefined=None) -> None:
    """The one report path of `extract --report` and `report`: an evaluation made by the
    protocol, written out (the report evaluates nothing itself); ``unrefined``: a refined
    tree's tree before refinement and its refinement record, shown beside it."""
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
        unrefined=unrefined,
    )
    print(f"wrote the report to {out}/ (open {page})")


def _refine(args, result):
    """``--refine``: refine the extracted tree and print before/after; returns the
    refinement's record and the result with the refined tree in place of the extracted one
    (its tree, arrays and evaluation: what ``tree.json``, ``report``, ``export`` and
    ``to_gymnasium_policy`` then use)."""
    import dataclasses
    import time

    from gailjax import refinement, trees

    env, expert, extraction, evaluated = (
        result.env,
        result.expert,
        result.extraction,
        result.evaluated,
    )
    _say("refining the thresholds for return ...")
    started = time.perf_counter()
    refined = refinement.refine(
        env,
        extraction,
        expert,
        seed=args.seed,
        n_eval_episodes=args.n_eval_episodes,
        test_set=evaluated.test_set,  # the extract's own: "before" repeats its record
        tolerance=result.tolerance,  # continuous actions: the extract's fidelity tolerance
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
    extraction = dataclasses.replace(extraction, tree=refined.tree, arrays=refined.arrays)
    as_refined = dataclasses.replace(
        result, extraction=extraction, evaluated=refined.evaluated, seconds=result.seconds + seconds
    )
    return {
        "config": refined.config,
        "selected": refined.selected,
        "selection_returns": refined.selection_returns,
        "before": refined.before.to_dict(),
        "after": refined.after.to_dict(),
        "rules": rules,
        "history": list(refined.history),
        "seconds": seconds,
    }, as_refined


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
    except OSError as err:
        if err.errno != errno.ENAMETOOLONG:
            raise
        # a path given on the command line that no file system takes, wherever it is first met
        print(
            f"gailjax {args.command}: error: {err.filename}: {err.strerror}; choose a shorter name",
            file=sys.stderr,
        )
        return 2
    except KeyboardInterrupt:  # Ctrl-C: said in one line, with the shell's code for it
        print(f"\ngailjax {args.command}: interrupted", file=sys.stderr)
        return INTERRUPTED


def console() -> None:
    """The ``gailjax`` command: :func:`main`, then an exit that skips the interpreter's
    teardown. Freeing the modules jax, scikit-learn and gymnax bring in takes a visible part of
    a second after the work is done (`benchmarks/cold_start.py` times it); nothing gailjax
    writes waits for it. The
    exit handlers (``atexit``: logging, Ray, multiprocessing, temporary folders) still run.
    The exit is the usual one where a non-daemon Python thread is still alive (daemon
    threads end with the process, as they do at the usual exit), and where the exit code is
    a message."""
    try:
        code = main()
    except SystemExit as done:  # argparse's --help and usage errors
        code = done.code
    if code is None:
        code = 0
    if not isinstance(code, int):  # a message: the usual exit prints it
        sys.exit(code)
    if any(t is not threading.main_thread() and not t.daemon for t in threading.enumerate()):
        sys.exit(code)
    atexit._run_exitfuncs()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (BrokenPipeError, ValueError):  # the reader has gone, or the stream is closed
            pass
        except OSError:  # e.g. a full disk: the output is lost, so say so (as Python does)
            code = code or 120
    os._exit(code)


if __name__ == "__main__":
    console()
