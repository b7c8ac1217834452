"""Tree extraction algorithms. Each is one function returning an :class:`Extraction`."""

from gailjax.algorithms.aggrevate import aggrevate
from gailjax.algorithms.base import Candidate, Extraction
from gailjax.algorithms.bc import behavioural_cloning
from gailjax.algorithms.dagger import dagger
from gailjax.algorithms.gail import GAILConfig, gail
from gailjax.algorithms.viper import viper

__all__ = [
    "Candidate",
    "Extraction",
    "GAILConfig",
    "aggrevate",
    "behavioural_cloning",
    "dagger",
    "gail",
    "viper",
]
