"""The ``gailjax`` command line: ``gailjax extract`` (the main job), ``report``, ``sweep``,
``tables``, ``train-expert``, ``export`` and ``envs``. This module parses and dispatches; each
command's body is its module of :mod:`gailjax.commands`, imported only when it runs."""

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
from gailjax.commands import INTERRUPTED, say
from gailjax.errors import GailjaxError
from gailjax.settings import ALGORITHM_INFO, ALL_ENV_NAMES, DEFAULT_ALGORITHM, EXPORT_FORMATS

EPILOG = """examples:
  gailjax extract                                   # CartPole-v1 zoo DQN, BC, depth 3, seed 0
  gailjax extract --env MountainCar-v0 --depth 2 --out runs/mc
  gailjax extract --algo gail --all-options         # the paper's GAIL, all four options
  gailjax extract --algo viper --env Acrobot-v1     # VIPER on the same zoo expert
  gailjax extract --expert my_expert.msgpack        # an expert from `gailjax train-expert`
  gailjax extract --env MountainCar-v0 --report     # also write the insight report (HTML)
  gailjax report runs/CartPole-v1-dagger-depth3-seed0   # the report of an earlier extract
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

    _add_extract(sub, compiling)
    _add_report(sub, compiling)
    _add_train_expert(sub, compiling)
    _add_sweep(sub, compiling)
    _add_tables(sub)
    _add_export(sub)
    _add_envs(sub)
    return parser


def _add_extract(sub, compiling) -> None:
    """``gailjax extract``'s flags: one ``add_argument`` a flag with its help (and the configs'
    flags, :func:`add_config_flags`); long because the main command has the most flags, each
    read once, in the order ``--help`` lists them."""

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
        default=DEFAULT_ALGORITHM,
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


# --- the commands: each runs its module of gailjax.commands, imported when it runs ----------------


def cmd_extract(args) -> int:
    from gailjax.commands import extract

    return extract.run(args)


def cmd_report(args) -> int:
    from gailjax.commands import report

    return report.run(args)


def cmd_train_expert(args) -> int:
    from gailjax.commands import train_expert

    return train_expert.run(args)


def cmd_sweep(args) -> int:
    from gailjax.commands import sweep

    return sweep.run(args)


def cmd_tables(args) -> int:
    from gailjax.commands import tables

    return tables.run(args)


def cmd_export(args) -> int:
    from gailjax.commands import export

    return export.run(args)


def cmd_envs(args) -> int:
    from gailjax.commands import envs

    return envs.run(args)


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
            say(f"warning: {message}")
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
