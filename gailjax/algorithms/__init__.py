"""Tree extraction algorithms. Each is one function returning an :class:`Extraction`."""

from gailjax.algorithms.base import Candidate, Extraction
from gailjax.algorithms.bc import behavioural_cloning
from gailjax.algorithms.gail import GAILConfig, gail

__all__ = ["Candidate", "Extraction", "GAILConfig", "behavioural_cloning", "gail"]
