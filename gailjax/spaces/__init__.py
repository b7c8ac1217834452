"""Action spaces: everything that differs between discrete and continuous actions, in one room.

An environment's actions are a :class:`Discrete` space (``n`` named actions; an action is an
int32 index in ``[0, n)``) or a :class:`Box` (``dim`` named dimensions; an action is a float32
vector in ``[low, high]``), small frozen (hashable, static) classes as gymnax's
``spaces.Discrete`` and ``spaces.Box``. The space decides what the two kinds decide
differently, so the code outside this module never asks which kind it holds:

==========================  ======================================  ===============================
question                    :class:`Discrete`                       :class:`Box`
==========================  ======================================  ===============================
one action                  ``()`` int32                            ``(dim,)`` float32
the tree that acts          a classifier                            a regressor, one output a dim
the action it takes         the leaf's class                        the leaf's values, clipped
an expert's function        action values; the action their argmax  the action, clipped to the box
"no action" (NaN or inf)    :data:`NONFINITE_ACTION`                any non-finite component
fidelity ("the same")       equal                                   within ``tau x range`` per dim
agreement beyond fidelity   none                                    mean abs error and R^2
the discriminator's ``a``   the index as a float                    each dim scaled to [-1, 1]
==========================  ======================================  ===============================

A new kind of space is one new class with these methods, not a branch in every room.

The package: ``base.py`` (what both share), ``discrete.py`` (:class:`Discrete`), ``box.py``
(:class:`Box`); their names are read from here.
"""

from __future__ import annotations

import numpy as np

from gailjax.errors import GailjaxError, GailjaxTypeError
from gailjax.spaces.base import (
    DEFAULT_TOLERANCE,
    NONFINITE_ACTION,
    Agreement,
    _Clipped,
    _Greedy,
    check_tolerance,
)
from gailjax.spaces.box import Box
from gailjax.spaces.discrete import Discrete

__all__ = [
    "DEFAULT_TOLERANCE",
    "EXPERT_ACT_FNS",
    "INDEX",
    "NONFINITE_ACTION",
    "SPACES",
    "ActionSpace",
    "Agreement",
    "Box",
    "Discrete",
    "ReadsItsSpace",
    "check_space",
    "check_tolerance",
    "from_gymnax",
]


ActionSpace = Discrete | Box


class ReadsItsSpace:
    """Read-only views of ``self.action_space`` for the holders of a space (an environment, an
    expert, an extraction), as their fields were before the spaces: for reading and printing;
    code that acts on a difference asks the space."""

    @property
    def n_actions(self) -> int:
        """Discrete: the number of actions; a box: its dimensions (the space's width)."""
        return self.action_space.width

    @property
    def action_dim(self) -> int:
        """A box's dimensions (1 for discrete actions: one index)."""
        return self.action_space.action_dim

    @property
    def action_low(self) -> tuple[float, ...] | None:
        """A box's lower bounds (None for discrete actions)."""
        return getattr(self.action_space, "low", None)

    @property
    def action_high(self) -> tuple[float, ...] | None:
        """A box's upper bounds (None for discrete actions)."""
        return getattr(self.action_space, "high", None)


SPACES = (Discrete, Box)
# the act_fns the spaces give their experts (expert_functions): the only ones whose NaN or inf
# values mean "no action" (:meth:`Discrete.missing`)
EXPERT_ACT_FNS = (_Greedy, _Clipped)

# an integer action of a discrete space whose size the caller checks (gailjax.fidelity's labels)
INDEX = Discrete(np.iinfo(np.int32).max)


def check_space(space, name: str = "action_space") -> ActionSpace:
    if not isinstance(space, SPACES):
        raise GailjaxTypeError(
            f"{name}: expected gailjax.Discrete(n) or gailjax.Box(low, high), got "
            f"{type(space).__name__}"
        )
    return space


def from_gymnax(space) -> ActionSpace:
    """The space of a gymnax (or gymnasium) action space: ``Discrete`` where it has ``n``, a
    flat ``Box`` where it has finite ``low < high``; anything else is refused."""
    n = getattr(space, "n", None)
    if n is not None:
        return Discrete(int(np.asarray(n)))
    if not hasattr(space, "low"):
        raise GailjaxError(
            f"env: gailjax needs a discrete or box action space, got {type(space).__name__}"
        )
    shape = tuple(space.shape)
    if len(shape) != 1:
        raise GailjaxError(f"env: gailjax needs a flat (vector) box of actions, got shape {shape}")
    low = np.broadcast_to(np.asarray(space.low, np.float64), shape)
    high = np.broadcast_to(np.asarray(space.high, np.float64), shape)
    if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high)) and np.all(low < high)):
        raise GailjaxError(
            f"env: gailjax needs finite action bounds low < high, got {low} .. {high}"
        )
    return Box(tuple(low), tuple(high))
