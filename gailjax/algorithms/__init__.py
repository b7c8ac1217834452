"""Tree extraction algorithms. Each is one function returning an :class:`Extraction`."""

from gailjax.algorithms.base import Candidate, Extraction
from gailjax.algorithms.bc import behavioural_cloning

__all__ = ["Candidate", "Extraction", "behavioural_cloning"]
