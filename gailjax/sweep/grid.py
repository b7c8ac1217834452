"""Grids of runs: env x depth x options x seeds x algorithm, with the paper's as a preset."""

from __future__ import annotations

import dataclasses
import itertools
import json
from typing import NamedTuple

from gailjax.algorithms.gail import FLAG_FIELDS
from gailjax.envs import CONTINUOUS_ENV_NAMES, ENV_NAMES
from gailjax.errors import GailjaxError

OPTION_NAMES = FLAG_FIELDS  # GAIL's four options, in the paper's column order (C-F)


class Options(NamedTuple):
    """GAIL's four options of a run, by name (the paper's columns C-F, in that order)."""

    own_generator_trajectories: bool = False
    access_to_expert: bool = False
    sample_with_cost: bool = False
    discriminate_with_cost: bool = False

    @property
    def code(self) -> str:
        """``"0101"``: the options as the run key spells them."""
        return "".join("1" if o else "0" for o in self)


assert Options._fields == OPTION_NAMES  # one order for the key, the tables and GAILConfig


@dataclasses.dataclass(frozen=True)
class RunSpec:
    """One run of a sweep: serialisable, hashable, and named by a stable key."""

    algorithm: str  # "gail", "bc", ...
    env: str
    depth: int
    run: int  # the paper's "run": a fresh one-episode expert trajectory each
    options: Options = Options()  # GAIL's four options
    replicate: int = 0  # BC baselines: several trees per (env, depth, run)

    @property
    def seed(self) -> int:
        """The run's seed: the same run index gives every algorithm the same expert data (the
        protocol's ``expert_data`` key). Replicates share it: they differ by the tree's
        ``random_state`` and by their evaluation episodes
        (``protocol.evaluation_key(seed, replicate)``)."""
        return 1000 * self.run

    def __post_init__(self):
        object.__setattr__(self, "options", Options(*(bool(o) for o in self.options)))

    @property
    def key(self) -> str:
        code = self.options.code
        return f"{self.algorithm}/{self.env}/d{self.depth}/o{code}/run{self.run}/r{self.replicate}"

    def to_dict(self) -> dict:
        out = dataclasses.asdict(self)
        out["options"] = self.options._asdict()
        out["seed"] = self.seed
        out["key"] = self.key
        return out

    @classmethod
    def from_dict(cls, d: dict) -> RunSpec:
        options = d["options"]
        options = Options(**options) if isinstance(options, dict) else Options(*options)
        return cls(
            algorithm=d["algorithm"],
            env=d["env"],
            depth=int(d["depth"]),
            run=int(d["run"]),
            options=options,
            replicate=int(d.get("replicate", 0)),
        )

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True)


OTHER_ALGORITHMS = ("dagger", "viper", "aggrevate")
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
    return env


def paper_grid(
    envs=ENV_NAMES,
    depths=(1, 2, 3),
    runs=(0, 1),
    bc_replicates: int = 3,
    others=OTHER_ALGORITHMS,
) -> list[RunSpec]:
    """The paper's grid: every env x depth {1,2,3} x all 16 option combinations x 2 runs
    (288 GAIL runs), plus the BC baselines (3 trees per env, depth and run: 54), plus, for the
    comparison on the same expert, DAgger, VIPER and AggreVaTe (``others``) once per env, depth
    and run (54)."""
    for algorithm in others:
        if algorithm not in OTHER_ALGORITHMS:
            raise GailjaxError(f"others: expected some of {OTHER_ALGORITHMS}, got {algorithm!r}")
    for env in envs:
        check_sweep_env(env, "envs")
    specs = [
        RunSpec("gail", env, depth, run, Options(*options))
        for env, depth, run in itertools.product(envs, depths, runs)
        for options in itertools.product((False, True), repeat=4)
    ]
    specs += [
        RunSpec("bc", env, depth, run, replicate=r)
        for env, depth, run in itertools.product(envs, depths, runs)
        for r in range(bc_replicates)
    ]
    specs += [
        RunSpec(algorithm, env, depth, run)
        for algorithm in others
        for env, depth, run in itertools.product(envs, depths, runs)
    ]
    return specs
