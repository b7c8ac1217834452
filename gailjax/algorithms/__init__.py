"""Tree extraction algorithms. Each is one function ``run(env, expert, config, *, seed)``
returning an :class:`Extraction`, with a frozen config class of its settings.

:data:`ALGORITHMS` names them: the CLI's ``--algo`` choices and flags, the sweep and
:func:`gailjax.extract` all read it, so an algorithm is registered in one place.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

from gailjax.algorithms.aggrevate import AggreVaTeConfig, aggrevate
from gailjax.algorithms.base import (
    BETA_SCHEDULES,
    Candidate,
    Extraction,
    IterativeConfig,
    ScheduleConfig,
    TreeConfig,
    beta_schedule,
)
from gailjax.algorithms.bc import BCConfig, behavioural_cloning
from gailjax.algorithms.dagger import DAggerConfig, dagger
from gailjax.algorithms.gail import GAILConfig, gail
from gailjax.algorithms.viper import VIPERConfig, viper
from gailjax.errors import GailjaxError
from gailjax.settings import ALGORITHM_INFO


class Algorithm(NamedTuple):
    """An extractor: its name, its function, its config class and a one-line title."""

    name: str
    run: Callable[..., Extraction]
    config: type[TreeConfig]
    label: str  # as written in prose and tables
    title: str


_RUN = {
    "bc": behavioural_cloning,
    "gail": gail,
    "dagger": dagger,
    "viper": viper,
    "aggrevate": aggrevate,
}
# names, configs, labels and titles from gailjax.settings (what the CLI lists without JAX)
ALGORITHMS: dict[str, Algorithm] = {
    name: Algorithm(name, _RUN[name], info.config, info.label, info.title)
    for name, info in ALGORITHM_INFO.items()
}


def algorithm(name: str) -> Algorithm:
    """The registered algorithm ``name``; an unknown name is an error listing the known."""
    if name not in ALGORITHMS:
        raise GailjaxError(f"algorithm: expected one of {tuple(ALGORITHMS)}, got {name!r}")
    return ALGORITHMS[name]


def algorithm_of(config: TreeConfig) -> Algorithm:
    """The algorithm whose config class ``config`` is."""
    for a in ALGORITHMS.values():
        if type(config) is a.config:
            return a
    raise GailjaxError(
        f"config: expected one of {', '.join(a.config.__name__ for a in ALGORITHMS.values())}, "
        f"got {type(config).__name__}"
    )


__all__ = [
    "ALGORITHMS",
    "BETA_SCHEDULES",
    "AggreVaTeConfig",
    "Algorithm",
    "BCConfig",
    "Candidate",
    "DAggerConfig",
    "Extraction",
    "GAILConfig",
    "IterativeConfig",
    "ScheduleConfig",
    "TreeConfig",
    "VIPERConfig",
    "aggrevate",
    "algorithm",
    "algorithm_of",
    "behavioural_cloning",
    "beta_schedule",
    "dagger",
    "gail",
    "viper",
]
