"""Grids of runs: env x depth x options x seeds x algorithm, with the paper's as a preset."""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import numbers

from gailjax.errors import GailjaxError
from gailjax.settings import (
    ALGORITHM_INFO,
    CONTINUOUS_ENV_NAMES,
    ENV_NAMES,
    FLAG_FIELDS,
    GAILOptions,
)

OPTION_NAMES = FLAG_FIELDS  # GAIL's four options, in the paper's column order (C-F)

# A run's seed is 1000 * run and a BC replicate's tree is fitted with random_state seed +
# replicate: below 1000 replicates, no two runs share a random_state, and every seed stays a
# valid one (< 2**32, gailjax.checks.check_seed)
MAX_REPLICATES = 1000
MAX_RUN = (2**32 - MAX_REPLICATES) // 1000  # 4,294,966
# The paper's grid is 396 runs (~7 minutes on 2 cores); 250 times that is days of work, and a
# grid larger than this is a slip (its list of runs alone would fill memory before any work)
MAX_GRID_RUNS = 100_000


# a run's options: the one spelling of GAIL's four (gailjax.settings.GAILOptions)
Options = GAILOptions


assert Options._fields == OPTION_NAMES  # one order for the key, the tables and GAILConfig


@dataclasses.dataclass(frozen=True)
class GridRun:
    """One run of a sweep: serialisable, hashable, and named by a stable key."""

    algorithm: str  # "gail", "bc", ...
    env: str
    depth: int
    run: int  # the paper's "run": a fresh one-episode expert trajectory each
    options: Options = Options()  # GAIL's four options
    replicate: int = 0  # BC baselines: several trees per (env, depth, run)
    # the algorithm's own config fields from the grid's table ([bc], [dagger], [viper],
    # [aggrevate]), sorted by name; () for the defaults (and for every row made before them)
    settings: tuple[tuple[str, object], ...] = ()

    @property
    def seed(self) -> int:
        """The run's seed: the same run index gives every algorithm the same expert data (the
        protocol's ``expert_data`` key). Replicates share it: they differ by the tree's
        ``random_state`` and by their evaluation episodes
        (``protocol.evaluation_key(seed, replicate)``)."""
        return 1000 * self.run

    def __post_init__(self):
        object.__setattr__(self, "options", Options(*(bool(o) for o in self.options)))
        object.__setattr__(self, "settings", tuple(sorted(dict(self.settings).items())))
        bounds = (("run", self.run, MAX_RUN), ("replicate", self.replicate, MAX_REPLICATES - 1))
        for name, value, high in bounds:
            integer = isinstance(value, numbers.Integral) and not isinstance(value, bool)
            if not (integer and 0 <= value <= high):
                raise GailjaxError(
                    f"{name}: expected an integer in [0, {high}] (a run's seed is 1000 * run, "
                    f"a BC replicate's random_state seed + replicate), got {value!r}"
                )

    @property
    def key(self) -> str:
        code = self.options.code
        key = f"{self.algorithm}/{self.env}/d{self.depth}/o{code}/run{self.run}/r{self.replicate}"
        if self.settings:  # a run with other settings is another run (the defaults' key as before)
            text = json.dumps(dict(self.settings), sort_keys=True, default=str)
            key += f"/s{hashlib.sha256(text.encode()).hexdigest()[:12]}"
        return key

    def to_dict(self) -> dict:
        out = dataclasses.asdict(self)
        out["options"] = self.options._asdict()
        out["settings"] = dict(self.settings)
        out["seed"] = self.seed
        out["key"] = self.key
        return out

    @classmethod
    def from_dict(cls, d: dict) -> GridRun:
        options = d["options"]
        options = Options(**options) if isinstance(options, dict) else Options(*options)
        return cls(
            algorithm=d["algorithm"],
            env=d["env"],
            depth=int(d["depth"]),
            run=int(d["run"]),
            options=options,
            replicate=int(d.get("replicate", 0)),
            settings=d.get("settings") or {},  # rows made before grid tables have none
        )

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True)


# the registry's algorithms (gailjax.settings.ALGORITHM_INFO): GAIL's runs and their BC
# baselines are the paper's grid; the others are the grid's extra columns
OTHER_ALGORITHMS = tuple(name for name in ALGORITHM_INFO if name not in ("gail", "bc"))
ALGORITHMS = ("gail", "bc", *OTHER_ALGORITHMS)


def check_sweep_env(env: str, where: str) -> str:
    """The sweep runs the paper's grid on discrete actions; a continuous env is refused."""
    if env in CONTINUOUS_ENV_NAMES:
        raise GailjaxError(
            f"{where}: {env} has continuous actions; the sweep runs the paper's grid, whose "
            "runs and tables (exact-match fidelity, the paper's columns, AggreVaTe) are for "
            f"discrete actions ({', '.join(ENV_NAMES)}); extract continuous trees one at a time "
            f"with `gailjax extract --env {env} --algo gail` (or bc, dagger, viper)"
        )
    if env not in ENV_NAMES and _on_host(env):
        raise GailjaxError(
            f"{where}: {env} is a gymnasium environment stepped on the host; the sweep runs "
            "the paper's grid, whose AggreVaTe runs branch rollouts from visited states (a "
            "host env cannot restore a state) and whose lockstep groups are sized for JAX "
            f"rollouts; extract on it one run at a time with "
            f"`gailjax extract --env {env} --algo bc` (or gail, dagger, viper)"
        )
    return env


def _on_host(env: str) -> bool:
    """Whether ``env`` names a gymnasium environment (asked only of names the sweep does not
    know, so the sweep's own names never import gymnasium)."""
    from gailjax import envs

    try:
        return envs.resolve(env)[0] == "host"
    except GailjaxError:
        return False


def check_grid_size(n_runs: int, where: str = "grid") -> int:
    """A grid of at most :data:`MAX_GRID_RUNS` runs, checked before its runs are listed."""
    if n_runs > MAX_GRID_RUNS:
        raise GailjaxError(
            f"{where}: {n_runs} runs is more than the maximum, {MAX_GRID_RUNS} runs in one grid; "
            "split it into several grids (each into its own --out) or use fewer envs, depths, "
            "runs or replicates"
        )
    return n_runs


RunSpec = GridRun  # the old name (kept for one release)


def paper_grid(
    envs=ENV_NAMES,
    depths=(1, 2, 3),
    runs=(0, 1),
    bc_replicates: int = 3,
    others=OTHER_ALGORITHMS,
    options=None,
    tables=None,
) -> list[GridRun]:
    """The paper's grid: every env x depth {1,2,3} x all 16 option combinations x 2 runs
    (288 GAIL runs), plus the BC baselines (3 trees per env, depth and run: 54), plus, for the
    comparison on the same expert, DAgger, VIPER and AggreVaTe (``others``) once per env, depth
    and run (54). ``options``: the GAIL option combinations to run (4 booleans each; default
    all 16). ``tables``: ``{algorithm: settings}`` of BC, DAgger, VIPER and AggreVaTe (a grid
    file's ``[bc]``, ``[dagger]``, ... tables), carried in each of its runs."""
    tables = tables or {}
    for algorithm in others:
        if algorithm not in OTHER_ALGORITHMS:
            raise GailjaxError(f"others: expected some of {OTHER_ALGORITHMS}, got {algorithm!r}")
    for env in envs:
        check_sweep_env(env, "envs")
    if isinstance(bc_replicates, bool) or not isinstance(bc_replicates, int):
        raise GailjaxError(f"bc_replicates: expected an integer, got {bc_replicates!r}")
    if not 0 <= bc_replicates <= MAX_REPLICATES:
        raise GailjaxError(
            f"bc_replicates: expected an integer in [0, {MAX_REPLICATES}] (replicates differ by "
            f"random_state seed + replicate, and runs' seeds are 1000 apart), got {bc_replicates}"
        )
    combos = list(itertools.product((False, True), repeat=4))
    if options is not None:
        chosen = {tuple(bool(x) for x in o) for o in options}
        combos = [o for o in combos if o in chosen]
    per_run = len(combos) + bc_replicates + len(others)
    check_grid_size(len(envs) * len(depths) * len(runs) * per_run)
    grid_runs = [
        GridRun("gail", env, depth, run, Options(*combo))
        for env, depth, run in itertools.product(envs, depths, runs)
        for combo in combos
    ]
    grid_runs += [
        GridRun("bc", env, depth, run, replicate=r, settings=tables.get("bc", ()))
        for env, depth, run in itertools.product(envs, depths, runs)
        for r in range(bc_replicates)
    ]
    grid_runs += [
        GridRun(algorithm, env, depth, run, settings=tables.get(algorithm, ()))
        for algorithm in others
        for env, depth, run in itertools.product(envs, depths, runs)
    ]
    return grid_runs
