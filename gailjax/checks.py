"""The checks every public boundary shares: each written once, each error naming the argument.

A ground-floor module (it imports only :mod:`gailjax.errors` and numpy), so every room
above can use it.
"""

from __future__ import annotations

import numpy as np

from gailjax.errors import GailjaxError, GailjaxTypeError

MAX_DEPTH = 16  # compiled trees have 2**(d+1) - 1 nodes

# The largest counts a user may ask for (issue 34): generous for real use, yet small enough that
# a slip (a few zeros too many) is refused at once, not met as a hang or a growing process.
# Episodes: an evaluation, a test set, a training or selection batch is one rollout batch held
# in memory at once, about 17 KB per Acrobot-v1 episode and 22 KB per MountainCarContinuous-v0
# episode; 10,000 Acrobot-v1 episodes roll out in ~10 s at 0.75 GB, and the paper uses 100
MAX_EPISODES = 10_000
# Rounds (GAIL's epochs, the DAgger family's iterations, refinement's generations): each fits
# a tree and scores it on selection episodes; the paper's 10, a hundred times over
MAX_ROUNDS = 1_000
# Gradient steps per round (GAIL's disc_steps, 500 in the paper): 2,000 times the paper's
MAX_STEPS = 1_000_000
# Pairs or perturbed trees drawn per round (VIPER's sample_budget, 20,000; refinement's
# population, 32): an array of this many rows per round, ~0.25 GB at 6 features
MAX_SAMPLES = 10_000_000
# Environment steps to train an expert for (the zoo's are 20,000-400,000)
MAX_TRAINING_STEPS = 100_000_000


def check_positive_int(value, name: str) -> int:
    """``value`` as an ``int`` if it is an integer >= 1 (``True`` is not one)."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise GailjaxError(f"{name}: expected an integer >= 1, got {value!r}")
    return int(value)


def check_count(value, name: str, maximum: int, what: str = "") -> int:
    """``value`` as an ``int`` if it is an integer in ``[1, maximum]`` (one of the ``MAX_``
    constants above); above it, the error names the value, the maximum (``what`` says what it
    counts) and what to do."""
    value = check_positive_int(value, name)
    if value > maximum:
        counted = f" {what}" if what else ""
        raise GailjaxError(
            f"{name}: {value} is more than the maximum, {maximum}{counted}; use at most {maximum}"
        )
    return value


def check_episodes(value, name: str) -> int:
    """A number of episodes in ``[1, MAX_EPISODES]``."""
    return check_count(value, name, MAX_EPISODES, "episodes")


def check_nonnegative(value, name: str) -> float:
    """``value`` as a ``float`` if it is a finite number >= 0."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise GailjaxError(f"{name}: expected a number >= 0, got {value!r}")
    if not np.isfinite(value) or value < 0:
        raise GailjaxError(f"{name}: expected a finite value >= 0, got {value}")
    return float(value)


def check_unit_interval(value, name: str) -> float:
    """``value`` as a ``float`` if it is a number in ``[0, 1]``."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise GailjaxError(f"{name}: expected a number in [0, 1], got {value!r}")
    if not 0.0 <= value <= 1.0:
        raise GailjaxError(f"{name}: expected a number in [0, 1], got {value}")
    return float(value)


def check_flag(value, name: str) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise GailjaxError(f"{name}: expected True or False, got {value!r}")
    return bool(value)


def check_choice(value, choices, name: str):
    if value not in choices:
        raise GailjaxError(f"{name}: expected one of {tuple(choices)}, got {value!r}")
    return value


def check_seed(seed, name: str = "seed") -> int:
    """An integer seed in ``[0, 2**32)`` (what ``jax.random.key`` takes without wrapping)."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise GailjaxError(f"{name}: expected an integer, got {seed!r}")
    if not 0 <= int(seed) < 2**32:
        raise GailjaxError(f"{name}: expected an integer in [0, 2**32), got {seed}")
    return int(seed)


def check_depth(max_depth, name: str = "max_depth") -> int:
    """A tree depth in ``[1, MAX_DEPTH]``."""
    if isinstance(max_depth, bool) or not isinstance(max_depth, (int, np.integer)):
        raise GailjaxError(f"{name}: expected an integer >= 1, got {max_depth!r}")
    if max_depth < 1:
        raise GailjaxError(f"{name}: a tree needs depth >= 1, got {max_depth}")
    if max_depth > MAX_DEPTH:
        raise GailjaxError(
            f"{name}: {max_depth} is too deep to compile (capacity 2**(d+1)-1 nodes); "
            f"use <= {MAX_DEPTH} (readable trees are depth 1-5)"
        )
    return int(max_depth)


def check_states(
    states,
    *,
    name: str,
    allow_inf: bool = False,
    n_features: int | None = None,
    nan: bool = True,
) -> np.ndarray:
    """float32 ``[N, d]`` (or ``[d]``) states; NaN is always an error, +-inf unless allowed.

    ``nan=False`` leaves the NaN scan to a caller that finds NaN on its own way through the
    states and then calls this again to raise (the compiled trees' checked predictors); the
    other checks stay."""
    arr = np.asarray(states)
    if arr.dtype == object or not (
        np.issubdtype(arr.dtype, np.floating) or np.issubdtype(arr.dtype, np.integer)
    ):
        raise GailjaxTypeError(f"{name}: expected numeric states, got dtype {arr.dtype}")
    if arr.ndim not in (1, 2):
        raise GailjaxError(
            f"{name}: expected shape [N, n_features] or [n_features], got {arr.shape}"
        )
    if n_features is not None and arr.shape[-1] != n_features:
        raise GailjaxError(
            f"{name}: states have {arr.shape[-1]} features but the tree was fitted on {n_features}"
        )
    with np.errstate(over="ignore"):
        arr = arr.astype(np.float32, copy=False)
    # fast check first (a max propagates NaN: one pass, no temporary), locate only on failure
    if nan and arr.size and np.isnan(arr.max()):
        nan_rows = np.isnan(arr.reshape(-1, arr.shape[-1])).any(axis=-1)
        first = int(np.argmax(nan_rows))
        raise GailjaxError(
            f"{name}: contains NaN ({int(nan_rows.sum())} state(s), first at row {first}); "
            "a NaN state has no place in a decision tree: clean or drop it first"
        )
    if not allow_inf and arr.size and (np.isinf(arr.max()) or np.isinf(arr.min())):
        raise GailjaxError(f"{name}: contains +-inf (or values beyond float32 range)")
    return arr
