"""An :class:`~gailjax.policies.Expert` from your own code: :func:`expert_from_function` (a JAX
function), :func:`expert_from_flax` (a Flax module and its params), :func:`expert_from_numpy`
(numpy code, called through a host callback), and their deprecated ``continuous_*`` aliases.
The contract they build to is :mod:`gailjax.policies`'s; their names are read from there too."""

from __future__ import annotations

import dataclasses
import warnings
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from gailjax import spaces
from gailjax.errors import GailjaxError, GailjaxTypeError
from gailjax.policies import _HOST_ERRORS, Expert


def action_space_of(n_actions=None, action_low=None, action_high=None, action_space=None):
    """The action space an expert constructor's arguments name: ``action_space`` itself, else
    ``n_actions`` (:class:`~gailjax.spaces.Discrete`) or ``action_low`` and ``action_high``
    (a :class:`~gailjax.spaces.Box`), exactly one of the three."""
    given = [
        action_space is not None,
        n_actions is not None,
        action_low is not None or action_high is not None,
    ]
    if sum(given) != 1:
        raise GailjaxError(
            "n_actions, action_low/action_high, action_space: give exactly one (n_actions for "
            "discrete actions, action_low and action_high for a box, or a gailjax.Discrete / "
            "gailjax.Box)"
        )
    if action_space is not None:
        return spaces.check_space(action_space)
    if n_actions is not None:
        return spaces.Discrete(n_actions)
    if action_low is None or action_high is None:
        raise GailjaxError("action_low, action_high: give both")
    return spaces.Box(action_low, action_high)


def _check_callables(fn, what: str, critic) -> None:
    """``fn`` is a callable (``what`` it maps), and ``critic`` one too if given."""
    if not callable(fn):
        raise GailjaxTypeError(f"fn: expected a callable {what}, got {type(fn).__name__}")
    if critic is not None and not callable(critic):
        raise GailjaxTypeError(f"critic: expected a callable (obs, action) -> Q, got {critic!r}")


def _make_expert(fn, params, *, name, kind, obs_dim, space, critic_fn=None, check=True) -> Expert:
    """The one Expert builder: ``fn(params, obs)`` gives what ``space`` says an expert's
    function gives (action values of a discrete space, the action of a box)."""
    space = spaces.check_space(space)
    kind = space.expert_kind if kind is None else kind
    if kind not in space.expert_kinds:
        raise GailjaxError(f"kind: expected one of {space.expert_kinds}, got {kind!r}")
    if isinstance(obs_dim, bool) or not isinstance(obs_dim, (int, np.integer)) or obs_dim < 1:
        raise GailjaxError(f"obs_dim: expected an integer >= 1, got {obs_dim!r}")
    act_fn, values_fn = space.expert_functions(fn)
    expert = Expert(
        params=params,
        act_fn=act_fn,
        name=name,
        values_fn=values_fn,
        critic_fn=critic_fn,
        kind=kind,
        action_space=space,
        obs_dim=int(obs_dim),
    )
    if check:
        _probe(expert, fn)
    return expert


def _probe(expert: Expert, fn) -> None:
    """Call the expert once on a small batch at the boundary: what its function returns (shape,
    finiteness) and its critic's, named."""
    probe = np.random.default_rng(0).uniform(-0.05, 0.05, (4, expert.obs_dim)).astype(np.float32)
    if isinstance(fn, _NumpyValues):
        fn.host(probe)  # on the host: its own errors, not a callback traceback
    space = expert.action_space
    width = space.expert_output_width()
    try:
        out = jax.vmap(lambda o: fn(expert.params, o))(jnp.asarray(probe))
    except Exception as err:  # the user's function failed on a correctly shaped batch
        raise GailjaxError(
            f"expert {expert.name!r}: calling it on observations of shape ({expert.obs_dim},) "
            f"failed: {err}"
        ) from err
    if out.shape != (4, width):
        raise GailjaxError(
            f"expert {expert.name!r}: expected {space.expert_output}, got shape "
            f"{tuple(out.shape[1:])}"
        )
    if not bool(jnp.all(jnp.isfinite(out))):
        raise GailjaxError(f"expert {expert.name!r}: returned {space.expert_nonfinite} {out[0]}")
    if expert.critic_fn is not None:
        actions = jax.vmap(lambda o: expert.act(o, jax.random.key(0)))(jnp.asarray(probe))
        try:
            q = jax.vmap(expert.q_value)(jnp.asarray(probe), actions)
        except Exception as err:
            raise GailjaxError(
                f"expert {expert.name!r}: its critic failed on one state and action: {err}"
            ) from err
        if not bool(jnp.all(jnp.isfinite(q))):
            raise GailjaxError(f"expert {expert.name!r}: its critic returned non-finite Q {q}")


@dataclasses.dataclass(frozen=True)
class _PlainValues:
    fn: Callable[[jax.Array], jax.Array]

    def __call__(self, params, obs):
        del params
        return jnp.asarray(self.fn(obs), jnp.float32)


@dataclasses.dataclass(frozen=True)
class _PlainCritic:
    fn: Callable[[jax.Array, jax.Array], jax.Array]

    def __call__(self, params, obs, action):
        del params
        return self.fn(obs, action)


def expert_from_function(
    fn: Callable[[jax.Array], jax.Array],
    *,
    obs_dim: int,
    n_actions: int | None = None,
    action_low=None,
    action_high=None,
    action_space=None,
    kind: str | None = None,
    critic: Callable[[jax.Array, jax.Array], jax.Array] | None = None,
    name: str | None = None,
) -> Expert:
    """An expert from a pure, jittable JAX function of one observation ``obs[obs_dim]``.

    Discrete actions (``n_actions``): ``fn`` gives the action values ``[n_actions]`` (``kind``:
    ``"q_values"``, ``"logits"`` or ``"probabilities"``); the action is their argmax. A box
    (``action_low``, ``action_high``): ``fn`` gives the action ``[action_dim]``, clipped to the
    box. ``action_space`` (a :class:`~gailjax.spaces.Discrete` or :class:`~gailjax.spaces.Box`)
    may stand for either. ``critic(obs, action) -> Q(s, a)`` is optional.
    """
    _check_callables(fn, "obs -> action values", critic)
    space = action_space_of(n_actions, action_low, action_high, action_space)
    return _make_expert(
        _PlainValues(fn),
        (),
        name=name or getattr(fn, "__name__", "expert"),
        kind=kind,
        obs_dim=obs_dim,
        space=space,
        critic_fn=None if critic is None else _PlainCritic(critic),
    )


@dataclasses.dataclass(frozen=True)
class _FlaxValues:
    module: Any  # a flax.linen Module: hashable, compared by its fields

    def __call__(self, params, obs):
        return jnp.asarray(self.module.apply(params, obs), jnp.float32)


@dataclasses.dataclass(frozen=True)
class _FlaxActor:
    """A flax module whose params sit beside a critic's: ``params["actor"]``."""

    module: Any

    def __call__(self, params, obs):
        return self.module.apply(params["actor"], obs)


@dataclasses.dataclass(frozen=True)
class _FlaxCritic:
    module: Any

    def __call__(self, params, obs, action):
        return self.module.apply(params["critic"], obs, action)


def expert_from_flax(
    module,
    params,
    *,
    obs_dim: int,
    n_actions: int | None = None,
    action_low=None,
    action_high=None,
    action_space=None,
    kind: str | None = None,
    critic=None,
    critic_params=None,
    name: str | None = None,
    check: bool = True,
) -> Expert:
    """An expert from a flax ``module`` and its ``params``: ``module.apply(params, obs)`` gives
    one observation's action values (``n_actions``) or action (a box: ``action_low``,
    ``action_high``), as :func:`expert_from_function`; optionally a flax ``critic``
    (``critic.apply(critic_params, obs, action) -> Q``; the expert's params are then
    ``{"actor": params, "critic": critic_params}``).

    ``check=False`` skips the boundary probe (which runs the module on the host), for building
    an expert from traced params inside ``jit``, e.g. to evaluate a network while training it.
    """
    for arg, value in (("module", module), ("critic", critic)):
        if value is not None and not hasattr(value, "apply"):
            raise GailjaxTypeError(
                f"{arg}: expected a flax.linen Module, got {type(value).__name__}"
            )
    if (critic is None) != (critic_params is None):
        raise GailjaxError("critic, critic_params: give both or neither")
    space = action_space_of(n_actions, action_low, action_high, action_space)
    if critic is None:
        fn, critic_fn = _FlaxValues(module), None
    else:  # two networks' params side by side
        fn, critic_fn = _FlaxActor(module), _FlaxCritic(critic)
        params = {"actor": params, "critic": critic_params}
    return _make_expert(
        fn,
        params,
        name=name or type(module).__name__,
        kind=kind,
        obs_dim=obs_dim,
        space=space,
        critic_fn=critic_fn,
        check=check,
    )


@dataclasses.dataclass(frozen=True)
class _NumpyValues:
    """A host function on a batch ``[B, obs_dim] -> [B, width]``, called via pure_callback.

    Under ``vmap`` the callback receives the whole batch at once (``vmap_method="expand_dims"``),
    so a PyTorch or other model runs once per step for all episodes, not once per episode.
    """

    fn: Callable[[np.ndarray], np.ndarray]
    obs_dim: int
    width: int  # the output's width: action values, or a box's dimensions
    name: str

    def host(self, obs: np.ndarray) -> np.ndarray:
        batch = np.asarray(obs, np.float32).reshape(-1, self.obs_dim)
        values = np.asarray(self.fn(batch), dtype=np.float32)
        if values.shape != (batch.shape[0], self.width):
            raise GailjaxError(
                f"expert {self.name!r}: for observations of shape {batch.shape} it returned "
                f"shape {values.shape}; expected ({batch.shape[0]}, {self.width})"
            )
        if not np.all(np.isfinite(values)):
            raise GailjaxError(f"expert {self.name!r}: returned non-finite action values")
        return values.reshape(*obs.shape[:-1], self.width)

    def from_callback(self, obs: np.ndarray) -> np.ndarray:
        """:meth:`host` as the callback calls it: an exception cannot cross the callback
        cleanly, so it is remembered and the values are NaN, which the boundary checks report
        (with this message) as a clear error."""
        try:
            return self.host(obs)
        except Exception as err:  # the user's function: anything can go wrong in it
            _HOST_ERRORS[self.name] = f"{type(err).__name__}: {err}"
            return np.full((*np.shape(obs)[:-1], self.width), np.nan, np.float32)

    def __call__(self, params, obs):
        del params
        out = jax.ShapeDtypeStruct((self.width,), jnp.float32)
        return jax.pure_callback(self.from_callback, out, obs, vmap_method="expand_dims")


@dataclasses.dataclass(frozen=True)
class _NumpyCritic:
    """A host critic on a batch ``(obs [B, obs_dim], action [B, action_dim]) -> Q [B]``."""

    fn: Callable[[np.ndarray, np.ndarray], np.ndarray]
    name: str

    def from_callback(self, obs, action):
        obs, action = np.asarray(obs, np.float32), np.asarray(action, np.float32)
        batch = np.shape(obs)[:-1]
        try:  # always a batch [B, ...] for the user's function, even for one state
            flat_obs = obs.reshape(-1, obs.shape[-1])
            flat_action = np.broadcast_to(action, (*batch, action.shape[-1])).reshape(
                flat_obs.shape[0], -1
            )
            q = np.asarray(self.fn(flat_obs, flat_action), dtype=np.float32)
            if q.shape != (flat_obs.shape[0],):
                raise GailjaxError(
                    f"critic of {self.name!r}: expected Q of shape ({flat_obs.shape[0]},) for "
                    f"{flat_obs.shape[0]} states, got {q.shape}"
                )
            return q.reshape(batch)
        except Exception as err:  # the user's function: anything can go wrong in it
            _HOST_ERRORS[self.name] = f"{type(err).__name__}: {err}"
            return np.full(batch, np.nan, np.float32)

    def __call__(self, params, obs, action):
        del params
        out = jax.ShapeDtypeStruct((), jnp.float32)
        return jax.pure_callback(self.from_callback, out, obs, action, vmap_method="expand_dims")


def expert_from_numpy(
    fn: Callable[[np.ndarray], np.ndarray],
    *,
    obs_dim: int,
    n_actions: int | None = None,
    action_low=None,
    action_high=None,
    action_space=None,
    kind: str | None = None,
    critic: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
    name: str | None = None,
) -> Expert:
    """An expert from any host function on a batch, ``fn(obs[B, obs_dim])`` giving action values
    ``[B, n_actions]`` (discrete) or actions ``[B, action_dim]`` (a box; clipped), numpy in and
    array-like out, e.g. a PyTorch model wrapped in ``torch.no_grad``; and optionally
    ``critic(obs[B, obs_dim], action[B, action_dim]) -> Q[B]``. Called through
    ``pure_callback``, once per step for all episodes."""
    _check_callables(fn, "obs batch -> values", critic)
    space = action_space_of(n_actions, action_low, action_high, action_space)
    name = name or getattr(fn, "__name__", "numpy expert")
    values_fn = _NumpyValues(fn, int(obs_dim), space.expert_output_width(), name)
    return _make_expert(
        values_fn,
        (),
        name=name,
        kind=kind,
        obs_dim=obs_dim,
        space=space,
        critic_fn=None if critic is None else _NumpyCritic(critic, name),
    )


def _deprecated(old: str, new: str) -> None:
    warnings.warn(
        f"gailjax.{old} is deprecated and will be removed in the next release; use "
        f"gailjax.{new} (the same arguments: action_low and action_high make a box expert)",
        DeprecationWarning,
        stacklevel=3,
    )


def continuous_expert_from_function(
    fn, *, obs_dim, action_low, action_high, critic=None, name=None
):
    """Deprecated alias of :func:`expert_from_function` with a box (one release)."""
    _deprecated("continuous_expert_from_function", "expert_from_function")
    return expert_from_function(
        fn,
        obs_dim=obs_dim,
        action_low=action_low,
        action_high=action_high,
        critic=critic,
        name=name,
    )


def continuous_expert_from_flax(
    actor, actor_params, *, obs_dim, action_low, action_high, critic=None, critic_params=None,
    name=None, check=True,
):  # fmt: skip
    """Deprecated alias of :func:`expert_from_flax` with a box (one release)."""
    _deprecated("continuous_expert_from_flax", "expert_from_flax")
    return expert_from_flax(
        actor, actor_params, obs_dim=obs_dim, action_low=action_low, action_high=action_high,
        critic=critic, critic_params=critic_params, name=name, check=check,
    )  # fmt: skip


def continuous_expert_from_numpy(fn, *, obs_dim, action_low, action_high, critic=None, name=None):
    """Deprecated alias of :func:`expert_from_numpy` with a box (one release)."""
    _deprecated("continuous_expert_from_numpy", "expert_from_numpy")
    return expert_from_numpy(
        fn,
        obs_dim=obs_dim,
        action_low=action_low,
        action_high=action_high,
        critic=critic,
        name=name,
    )
