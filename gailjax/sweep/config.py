"""Grids from presets or TOML files.

A grid file (TOML)::

    envs = ["MountainCar-v0"]          # default: all three
    depths = [1, 2]                    # default: [1, 2, 3]
    runs = [0, 1]                      # default: [0, 1]
    options = "all"                    # or a list of [own, access, sample, discriminate] flags
    bc_replicates = 3                  # BC baselines per env, depth and run (0: none)
    others = ["dagger", "viper", "aggrevate"]  # once per env, depth and run (default: none)
    n_eval_episodes = 100              # evaluation episodes per run

    [gail]                             # any GAILConfig setting but depth and the four flags
    epochs = 10
    disc_steps = 500
"""

from __future__ import annotations

import itertools
import tomllib
from pathlib import Path

from gailjax.algorithms import GAILConfig
from gailjax.envs import ENV_NAMES
from gailjax.sweep.grid import OPTION_NAMES, OTHER_ALGORITHMS, RunSpec, paper_grid

PRESETS = {
    "paper": "the paper's grid: 3 envs x depth 1-3 x 16 option combinations x 2 runs (288 GAIL "
    "runs) + 3 BC trees per env, depth and run (54) + DAgger, VIPER and AggreVaTe per env, depth "
    "and run (54)",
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
}


def preset(name: str) -> tuple[list[RunSpec], dict]:
    """``(specs, settings)`` of a named preset."""
    if name == "paper":
        return paper_grid(), {"n_eval_episodes": 100, "gail": {}}
    if name == "smoke":
        specs = paper_grid(envs=("MountainCar-v0",), depths=(1,), runs=(0,), bc_replicates=1)
        keep = ((False,) * 4, (True,) * 4)
        specs = [s for s in specs if s.algorithm == "bc" or s.options in keep]
        return specs, {"n_eval_episodes": 10, "gail": {"epochs": 2, "disc_steps": 20}}
    raise ValueError(f"preset: expected one of {', '.join(PRESETS)}, got {name!r}")


def grid_from_file(path: str | Path) -> tuple[list[RunSpec], dict]:
    """``(specs, settings)`` from a TOML grid file (see the module docstring)."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"grid: no such file {path}")
    try:
        spec = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as err:
        raise ValueError(f"grid: {path} is not valid TOML: {err}") from err
    unknown = set(spec) - _KEYS
    if unknown:
        raise ValueError(f"grid: unknown keys {sorted(unknown)} in {path}; known: {sorted(_KEYS)}")
    envs = tuple(spec.get("envs", ENV_NAMES))
    for env in envs:
        if env not in ENV_NAMES:
            raise ValueError(f"grid: unknown environment {env!r}; known: {', '.join(ENV_NAMES)}")
    depths = tuple(int(d) for d in spec.get("depths", (1, 2, 3)))
    if any(d < 1 for d in depths):
        raise ValueError(f"grid: depths must be >= 1, got {list(depths)}")
    runs = tuple(int(r) for r in spec.get("runs", (0, 1)))
    options = spec.get("options", "all")
    if options == "all":
        combos = list(itertools.product((False, True), repeat=4))
    else:
        combos = [tuple(bool(x) for x in o) for o in options]
        if any(len(o) != 4 for o in combos):
            raise ValueError(
                "grid: each options entry is 4 flags [own, access, sample, discriminate]"
            )
    specs = [
        RunSpec("gail", env, depth, run, combo)
        for env, depth, run in itertools.product(envs, depths, runs)
        for combo in combos
    ]
    replicates = int(spec.get("bc_replicates", 3))
    specs += [
        RunSpec("bc", env, depth, run, replicate=r)
        for env, depth, run in itertools.product(envs, depths, runs)
        for r in range(replicates)
    ]
    others = tuple(spec.get("others", ()))
    for algorithm in others:
        if algorithm not in OTHER_ALGORITHMS:
            raise ValueError(
                f"grid: others: unknown algorithm {algorithm!r}; known: {list(OTHER_ALGORITHMS)}"
            )
    specs += [
        RunSpec(algorithm, env, depth, run)
        for algorithm in others
        for env, depth, run in itertools.product(envs, depths, runs)
    ]
    gail = dict(spec.get("gail", {}))
    fixed = {"depth", *OPTION_NAMES}
    if fixed & set(gail):
        raise ValueError(f"grid: [gail] cannot set {sorted(fixed & set(gail))}; the grid does")
    try:
        GAILConfig(**gail)
    except TypeError as err:
        raise ValueError(f"grid: [gail] in {path}: {err}") from err
    return specs, {"n_eval_episodes": int(spec.get("n_eval_episodes", 100)), "gail": gail}
