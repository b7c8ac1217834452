"""Grids from presets or TOML files.

A grid file (TOML)::

    envs = ["MountainCar-v0"]          # default: all three
    depths = [1, 2]                    # default: [1, 2, 3]
    runs = [0, 1]                      # default: [0, 1]; each <= 4294966 (seed 1000 * run)
    options = "all"                    # or a list of [own, access, sample, discriminate] flags
    bc_replicates = 3                  # BC baselines per env, depth and run (0: none; <= 1000)
    others = ["dagger", "viper", "aggrevate"]  # once per env, depth and run (default: none)
    n_eval_episodes = 100              # evaluation episodes per run (<= 10000)

    [gail]                             # any GAILConfig setting but depth and the four flags
    epochs = 10
    disc_steps = 500
    ccp_alpha = 0.013                  # every algorithm's pruning (default: "auto"; the
                                       # paper preset: the paper's 0.013)

    [dagger]                           # likewise [bc], [viper], [aggrevate]: any field of
    iterations = 5                     # the algorithm's config but depth (and BC's
                                       # random_state): the grid's; over [gail]'s pruning

A grid has at most 100,000 runs (gailjax.sweep.grid.MAX_GRID_RUNS); the counts' maxima are
explained in gailjax.checks and gailjax.sweep.grid.
"""

from __future__ import annotations

import dataclasses
import tomllib
from pathlib import Path

from gailjax.algorithms import GAILConfig
from gailjax.checks import MAX_DEPTH, MAX_EPISODES
from gailjax.envs import ENV_NAMES
from gailjax.errors import GailjaxError, GailjaxFileNotFoundError
from gailjax.settings import ALGORITHM_INFO, PAPER_CCP_ALPHA
from gailjax.sweep.grid import (
    MAX_REPLICATES,
    MAX_RUN,
    OPTION_NAMES,
    OTHER_ALGORITHMS,
    GridRun,
    check_grid_size,
    check_sweep_env,
    paper_grid,
)

PRESETS = {
    "paper": "the paper's grid: 3 envs x depth 1-3 x 16 option combinations x 2 runs (288 GAIL "
    "runs) + 3 BC trees per env, depth and run (54) + DAgger, VIPER and AggreVaTe per env, depth "
    "and run (54), every fit pruned with the paper's ccp_alpha 0.013",
    "smoke": "MountainCar-v0, depth 1, no options / all options, 1 run, 1 BC tree, 1 DAgger, "
    "VIPER and AggreVaTe tree each, short GAIL",
}
_KEYS = {
    "envs",
    "depths",
    "runs",
    "options",
    "bc_replicates",
    "others",
    "n_eval_episodes",
    "gail",
    *OTHER_ALGORITHMS,
    "bc",
}
# what a grid fixes in each run, so no algorithm's table may set it
_GRID_FIELDS = {"depth": "the grid's depths", "random_state": "seed + replicate"}


def algorithm_table(name: str, table, path) -> dict:
    """A grid file's ``[bc]``, ``[dagger]``, ``[viper]`` or ``[aggrevate]`` table, checked
    against the fields of the algorithm's config (one line naming the table and the known
    fields) and their values, as the grid's runs carry it."""
    where = f"grid: [{name}] in {path}"
    config = ALGORITHM_INFO[name].config
    if not isinstance(table, dict):
        raise GailjaxError(f"{where}: expected a table of {config.__name__} fields, got {table!r}")
    known = [f.name for f in dataclasses.fields(config) if f.name not in _GRID_FIELDS]
    unknown = sorted(set(table) - set(known))
    if unknown:
        raise GailjaxError(f"{where}: unknown fields {unknown}; known: {', '.join(known)}")
    try:
        config.build(**table)
    except (TypeError, GailjaxError) as err:
        raise GailjaxError(f"{where}: {err}") from err
    return dict(table)


def preset(name: str) -> tuple[list[GridRun], dict]:
    """``(grid_runs, settings)`` of a named preset."""
    # the paper's reproduction keeps the paper's pruning, 0.013 for every fit of every
    # algorithm (not the library's default "auto"): its numbers are the paper's protocol
    if name == "paper":
        return paper_grid(), {"n_eval_episodes": 100, "gail": {"ccp_alpha": PAPER_CCP_ALPHA}}
    if name == "smoke":
        grid_runs = paper_grid(envs=("MountainCar-v0",), depths=(1,), runs=(0,), bc_replicates=1)
        keep = ((False,) * 4, (True,) * 4)
        grid_runs = [s for s in grid_runs if s.algorithm == "bc" or s.options in keep]
        gail = {"epochs": 2, "disc_steps": 20, "ccp_alpha": PAPER_CCP_ALPHA}
        return grid_runs, {"n_eval_episodes": 10, "gail": gail}
    raise GailjaxError(f"preset: expected one of {', '.join(PRESETS)}, got {name!r}")


def grid_from_file(path: str | Path) -> tuple[list[GridRun], dict]:
    """``(grid_runs, settings)`` from a TOML grid file (see the module docstring).

    The whole file is checked before any work starts: every key's type and range, with the
    key's name and the file in the message. Long because every key is checked here, in the
    order the module docstring lists them, by local helpers that share the file's path.
    """
    path = Path(path)
    if not path.is_file():
        raise GailjaxFileNotFoundError(f"grid: no such file {path}")
    try:
        document = tomllib.loads(path.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
        raise GailjaxError(f"grid: {path} is not valid TOML: {err}") from err
    unknown = set(document) - _KEYS
    if unknown:
        raise GailjaxError(
            f"grid: unknown keys {sorted(unknown)} in {path}; known: {sorted(_KEYS)}"
        )

    def bad(key, expected, value):
        return GailjaxError(f"grid: {key} in {path}: expected {expected}, got {value!r}")

    def integer(key, value, low, high=None, why=""):
        if isinstance(value, bool) or not isinstance(value, int) or value < low:
            raise bad(key, f"an integer >= {low}", value)
        if high is not None and value > high:
            raise bad(key, f"an integer <= {high}{why}", value)
        return value

    def listing(key, default):
        value = document.get(key, default)
        if not isinstance(value, (list, tuple)):
            raise bad(key, "a list", value)
        return tuple(value)

    envs = listing("envs", ENV_NAMES)
    for env in envs:
        check_sweep_env(env, f"grid: envs in {path}")
        if env not in ENV_NAMES:
            raise GailjaxError(
                f"grid: envs in {path}: unknown environment {env!r}; known: {', '.join(ENV_NAMES)}"
            )
    depths = tuple(integer("depths", d, 1, MAX_DEPTH) for d in listing("depths", (1, 2, 3)))
    runs = tuple(
        integer("runs", r, 0, MAX_RUN, " (a run's seed is 1000 * run, below 2**32)")
        for r in listing("runs", (0, 1))
    )
    options = document.get("options", "all")
    if options == "all":
        combos = None
    else:
        if not isinstance(options, list):
            raise bad("options", '"all" or a list of [own, access, sample, discriminate]', options)
        for o in options:
            if not isinstance(o, list) or len(o) != 4 or not all(isinstance(x, bool) for x in o):
                raise bad("options", "entries of 4 booleans [own, access, sample, discriminate]", o)
        combos = {tuple(o) for o in options}
    replicates = integer(
        "bc_replicates",
        document.get("bc_replicates", 3),
        0,
        MAX_REPLICATES,
        " (a replicate's random_state is seed + replicate, and runs' seeds are 1000 apart)",
    )
    others = listing("others", ())
    for algorithm in others:
        if algorithm not in OTHER_ALGORITHMS:
            raise GailjaxError(
                f"grid: others in {path}: unknown algorithm {algorithm!r}; known: "
                f"{list(OTHER_ALGORITHMS)}"
            )
    n_eval_episodes = integer(
        "n_eval_episodes",
        document.get("n_eval_episodes", 100),
        1,
        MAX_EPISODES,
        " (the evaluation episodes are held in memory at once)",
    )
    gail = document.get("gail", {})
    if not isinstance(gail, dict):
        raise bad("[gail]", "a table of GAILConfig settings", gail)
    fixed = {"depth", *OPTION_NAMES}
    if fixed & set(gail):
        raise GailjaxError(f"grid: [gail] cannot set {sorted(fixed & set(gail))}; the grid does")
    try:
        GAILConfig(**gail)
    except (TypeError, GailjaxError) as err:
        raise GailjaxError(f"grid: [gail] in {path}: {err}") from err
    n_combos = 16 if combos is None else len(combos)
    n_runs = len(envs) * len(depths) * len(runs) * (n_combos + replicates + len(others))
    check_grid_size(n_runs, f"grid: {path}")
    tables = {
        name: algorithm_table(name, document[name], path)
        for name in ("bc", *OTHER_ALGORITHMS)
        if name in document
    }
    grid_runs = paper_grid(
        envs, depths, runs, bc_replicates=replicates, others=others, options=combos, tables=tables
    )
    return grid_runs, {"n_eval_episodes": n_eval_episodes, "gail": dict(gail)}
