"""The policy contract, and the built-in closed-form controllers.

A :class:`Policy` is a pair (function, params), in the gymnax/optax style: ``act_fn(params, obs,
key) -> action`` maps ONE observation (shape ``[obs_dim]``) to one integer action (shape ``()``);
callers ``vmap`` it. ``act_fn`` is static: it is hashed into compiled functions, so use a
module-level function (not a fresh lambda per call) to keep compiled rollouts cached. ``params``
is a pytree of arrays and is traced: swapping a refitted tree of the same depth, or new network
weights, never recompiles.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from gailjax.errors import GailjaxError, GailjaxTypeError


@struct.dataclass
class Policy:
    """``act_fn(params, obs, key) -> int action`` for one observation; ``params`` traced."""

    params: Any
    act_fn: Callable[[Any, jax.Array, jax.Array], jax.Array] = struct.field(pytree_node=False)
    name: str = struct.field(pytree_node=False, default="policy")

    def act(self, obs: jax.Array, key: jax.Array) -> jax.Array:
        return self.act_fn(self.params, obs, key)


@dataclasses.dataclass(frozen=True)
class _Plain:
    """A user's ``fn(obs) -> action`` carried as static params-free policy.

    Frozen dataclass: equal (and so a compile-cache hit) whenever it wraps the same function.
    """

    fn: Callable[[jax.Array], jax.Array]

    def __call__(self, params, obs, key):
        del params, key
        return self.fn(obs)


def from_function(fn: Callable[[jax.Array], jax.Array], name: str | None = None) -> Policy:
    """Wrap a deterministic, jittable ``fn(obs) -> action`` (one observation) as a Policy."""
    if not callable(fn):
        raise GailjaxTypeError(f"fn: expected a callable obs -> action, got {type(fn).__name__}")
    return Policy(params=(), act_fn=_Plain(fn), name=name or getattr(fn, "__name__", "policy"))


def check_action(action: jax.Array, policy_name: str, action_dim: int | None = None) -> jax.Array:
    """Trace-time check that a policy returned ONE action: an integer (discrete, ``action_dim``
    None; returned as int32) or a float vector ``[action_dim]`` (continuous; as float32)."""
    if action_dim is not None:
        if jnp.shape(action) != (action_dim,):
            raise GailjaxError(
                f"policy {policy_name!r} returned an action of shape {jnp.shape(action)} for one "
                f"observation; a continuous action is a vector of shape ({action_dim},) (the "
                "environment's action dimensions; it is vmapped over episodes by the caller)"
            )
        if not jnp.issubdtype(jnp.result_type(action), jnp.floating):
            raise GailjaxTypeError(
                f"policy {policy_name!r} returned an action of dtype {jnp.result_type(action)}; "
                "continuous actions are floats"
            )
        return jnp.asarray(action, jnp.float32)
    if jnp.shape(action) != ():
        raise GailjaxError(
            f"policy {policy_name!r} returned an action of shape {jnp.shape(action)} for one "
            "observation; act_fn(params, obs, key) must return a scalar integer action "
            "(it is vmapped over episodes by the caller)"
        )
    dtype = jnp.result_type(action)
    if not jnp.issubdtype(dtype, jnp.integer):
        raise GailjaxTypeError(
            f"policy {policy_name!r} returned an action of dtype {dtype}; actions must be "
            "integers (an index into the action space), e.g. jnp.argmax(q_values)"
        )
    return jnp.asarray(action, jnp.int32)


@dataclasses.dataclass(frozen=True)
class _MixtureAct:
    """``act_fn`` of ``beta * first + (1 - beta) * second``: a fresh coin per step."""

    first: Callable
    second: Callable

    def __call__(self, params, obs, key):
        first_params, second_params, beta = params
        key_coin, key_first, key_second = jax.random.split(key, 3)
        a_first = self.first(first_params, obs, key_first)
        a_second = self.second(second_params, obs, key_second)
        return jnp.where(jax.random.uniform(key_coin) < beta, a_first, a_second)


def mixture(first: Policy, second: Policy, beta) -> Policy:
    """The policy that, at every step, acts as ``first`` with probability ``beta`` and as
    ``second`` otherwise (DAgger's ``beta_i E + (1 - beta_i) T``). ``beta`` is traced: a new
    value never recompiles."""
    return Policy(
        params=(first.params, second.params, jnp.float32(beta)),
        act_fn=_MixtureAct(first.act_fn, second.act_fn),
        name=f"mixture({first.name}, {second.name})",
    )


# --- Experts: policies that also expose their action values --------------------------------------

VALUE_KINDS = ("q_values", "logits", "probabilities")
# what an expert "chooses" where its action values are NaN or inf: no action at all. Checked
# inside jit at no cost, and reported at the public boundary (see check_labels).
NONFINITE_ACTION = -1
# the last exception each host (numpy) expert raised inside a callback, by expert name
_HOST_ERRORS: dict[str, str] = {}


@dataclasses.dataclass(frozen=True)
class _Greedy:
    """``act_fn`` of an expert: the argmax of its action values (ties to the lowest index)."""

    values_fn: Callable[[Any, jax.Array], jax.Array]

    def __call__(self, params, obs, key):
        del key
        values = self.values_fn(params, obs)
        action = jnp.argmax(values).astype(jnp.int32)
        return jnp.where(jnp.all(jnp.isfinite(values)), action, NONFINITE_ACTION)


def nonfinite_message(policy: Policy, n_states: int) -> str:
    """What to say when ``policy`` gave no action (NaN or inf values) in ``n_states`` states."""
    message = (
        f"expert {policy.name!r} returned NaN or inf action values in {n_states} state(s) met "
        "during a rollout or labelling; an expert must give finite values in every state"
    )
    host_error = _HOST_ERRORS.pop(policy.name, None)
    if host_error:
        message += f" (its host function raised: {host_error})"
    return message


def check_labels(policy: Policy, actions, valid=None) -> None:
    """Raise if ``policy`` (an expert) gave no action in a (valid) state: the boundary check of
    :data:`NONFINITE_ACTION`."""
    actions = np.asarray(actions)
    missing = actions == NONFINITE_ACTION
    if valid is not None:
        missing &= np.asarray(valid, bool)
    if missing.any():
        raise GailjaxError(nonfinite_message(policy, int(missing.sum())))


@struct.dataclass
class Expert(Policy):
    """A policy with action values: ``values_fn(params, obs) -> [n_actions]`` for one state.

    ``kind`` says what the values are: ``"q_values"`` (a DQN), ``"logits"`` or
    ``"probabilities"`` (a policy-gradient agent). The action is their argmax. Build experts with
    :func:`expert_from_function`, :func:`expert_from_flax` or :func:`expert_from_numpy`.
    """

    values_fn: Callable[[Any, jax.Array], jax.Array] | None = struct.field(
        pytree_node=False, default=None
    )
    kind: str = struct.field(pytree_node=False, default="q_values")
    n_actions: int = struct.field(pytree_node=False, default=0)
    obs_dim: int = struct.field(pytree_node=False, default=0)

    def values(self, obs: jax.Array) -> jax.Array:
        return self.values_fn(self.params, obs)

    def action_probabilities(self, obs: jax.Array) -> jax.Array:
        """``P(a|s)``: the probabilities as given, or the softmax of logits or Q-values."""
        values = self.values(obs)
        if self.kind == "probabilities":
            return values
        return jax.nn.softmax(values)


def _make_expert(values_fn, params, *, name, kind, obs_dim, n_actions, check=True) -> Expert:
    if kind not in VALUE_KINDS:
        raise GailjaxError(f"kind: expected one of {VALUE_KINDS}, got {kind!r}")
    for arg, value in (("obs_dim", obs_dim), ("n_actions", n_actions)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
            raise GailjaxError(f"{arg}: expected an integer >= 1, got {value!r}")
    expert = Expert(
        params=params,
        act_fn=_Greedy(values_fn),
        name=name,
        values_fn=values_fn,
        kind=kind,
        n_actions=int(n_actions),
        obs_dim=int(obs_dim),
    )
    if check:
        _probe(expert)
    return expert


def _probe(expert: Expert) -> None:
    """Call the expert once on a small batch at the boundary: shapes and finiteness, named."""
    probe = np.random.default_rng(0).uniform(-0.05, 0.05, (4, expert.obs_dim)).astype(np.float32)
    if isinstance(expert.values_fn, _NumpyValues):
        expert.values_fn.host(probe)  # on the host: its own errors, not a callback traceback
    try:
        values = jax.vmap(expert.values)(jnp.asarray(probe))
    except Exception as err:  # the user's function failed on a correctly shaped batch
        raise GailjaxError(
            f"expert {expert.name!r}: calling it on observations of shape ({expert.obs_dim},) "
            f"failed: {err}"
        ) from err
    if values.shape != (4, expert.n_actions):
        raise GailjaxError(
            f"expert {expert.name!r}: expected {expert.n_actions} action values per state "
            f"(shape ({expert.n_actions},)), got shape {tuple(values.shape[1:])}"
        )
    if not bool(jnp.all(jnp.isfinite(values))):
        raise GailjaxError(f"expert {expert.name!r}: returned non-finite action values {values[0]}")


@dataclasses.dataclass(frozen=True)
class _PlainValues:
    fn: Callable[[jax.Array], jax.Array]

    def __call__(self, params, obs):
        del params
        return jnp.asarray(self.fn(obs), jnp.float32)


def expert_from_function(
    fn: Callable[[jax.Array], jax.Array],
    *,
    obs_dim: int,
    n_actions: int,
    kind: str = "q_values",
    name: str | None = None,
) -> Expert:
    """An expert from a pure, jittable JAX ``fn(obs[obs_dim]) -> values[n_actions]``."""
    if not callable(fn):
        raise GailjaxTypeError(
            f"fn: expected a callable obs -> action values, got {type(fn).__name__}"
        )
    name = name or getattr(fn, "__name__", "expert")
    return _make_expert(
        _PlainValues(fn), (), name=name, kind=kind, obs_dim=obs_dim, n_actions=n_actions
    )


@dataclasses.dataclass(frozen=True)
class _FlaxValues:
    module: Any  # a flax.linen Module: hashable, compared by its fields

    def __call__(self, params, obs):
        return jnp.asarray(self.module.apply(params, obs), jnp.float32)


def expert_from_flax(
    module,
    params,
    *,
    obs_dim: int,
    n_actions: int,
    kind: str = "q_values",
    name: str | None = None,
    check: bool = True,
) -> Expert:
    """An expert from a flax ``module`` and its ``params``: ``module.apply(params, obs)`` gives
    the action values of one observation.

    ``check=False`` skips the boundary probe (which runs the module on the host), for building
    an expert from traced params inside ``jit``, e.g. to evaluate a network while training it.
    """
    if not hasattr(module, "apply"):
        raise GailjaxTypeError(f"module: expected a flax.linen Module, got {type(module).__name__}")
    name = name or type(module).__name__
    return _make_expert(
        _FlaxValues(module),
        params,
        name=name,
        kind=kind,
        obs_dim=obs_dim,
        n_actions=n_actions,
        check=check,
    )


@dataclasses.dataclass(frozen=True)
class _NumpyValues:
    """A host function on a batch ``[B, obs_dim] -> [B, n_actions]``, called via pure_callback.

    Under ``vmap`` the callback receives the whole batch at once (``vmap_method="expand_dims"``),
    so a PyTorch or other model runs once per step for all episodes, not once per episode.
    """

    fn: Callable[[np.ndarray], np.ndarray]
    obs_dim: int
    n_actions: int
    name: str

    def host(self, obs: np.ndarray) -> np.ndarray:
        batch = np.asarray(obs, np.float32).reshape(-1, self.obs_dim)
        values = np.asarray(self.fn(batch), dtype=np.float32)
        if values.shape != (batch.shape[0], self.n_actions):
            raise GailjaxError(
                f"expert {self.name!r}: for observations of shape {batch.shape} it returned "
                f"shape {values.shape}; expected ({batch.shape[0]}, {self.n_actions})"
            )
        if not np.all(np.isfinite(values)):
            raise GailjaxError(f"expert {self.name!r}: returned non-finite action values")
        return values.reshape(*obs.shape[:-1], self.n_actions)

    def from_callback(self, obs: np.ndarray) -> np.ndarray:
        """:meth:`host` as the callback calls it: an exception cannot cross the callback
        cleanly, so it is remembered and the values are NaN, which the boundary checks report
        (with this message) as a clear error."""
        try:
            return self.host(obs)
        except Exception as err:  # the user's function: anything can go wrong in it
            _HOST_ERRORS[self.name] = f"{type(err).__name__}: {err}"
            return np.full((*np.shape(obs)[:-1], self.n_actions), np.nan, np.float32)

    def __call__(self, params, obs):
        del params
        out = jax.ShapeDtypeStruct((self.n_actions,), jnp.float32)
        return jax.pure_callback(self.from_callback, out, obs, vmap_method="expand_dims")


def expert_from_numpy(
    fn: Callable[[np.ndarray], np.ndarray],
    *,
    obs_dim: int,
    n_actions: int,
    kind: str = "q_values",
    name: str | None = None,
) -> Expert:
    """An expert from any host function on a batch: ``fn(obs[B, obs_dim]) -> values[B, n_actions]``
    (numpy in, array-like out), e.g. a PyTorch model wrapped in ``torch.no_grad``."""
    if not callable(fn):
        raise GailjaxTypeError(
            f"fn: expected a callable obs batch -> values, got {type(fn).__name__}"
        )
    name = name or getattr(fn, "__name__", "numpy expert")
    values_fn = _NumpyValues(fn, int(obs_dim), int(n_actions), name)
    return _make_expert(values_fn, (), name=name, kind=kind, obs_dim=obs_dim, n_actions=n_actions)


# --- Continuous experts: a deterministic action in the box, and a critic where there is one ------


@dataclasses.dataclass(frozen=True)
class _Clipped:
    """``act_fn`` of a continuous expert: its deterministic action, clipped to the box."""

    action_fn: Callable[[Any, jax.Array], jax.Array]
    low: tuple[float, ...]
    high: tuple[float, ...]

    def __call__(self, params, obs, key):
        del key
        action = jnp.asarray(self.action_fn(params, obs), jnp.float32)
        return jnp.clip(action, jnp.asarray(self.low), jnp.asarray(self.high))


@struct.dataclass
class ContinuousExpert(Policy):
    """A continuous-action expert: ``act(obs) -> [action_dim]`` deterministic and inside
    ``[action_low, action_high]``, and optionally a critic ``critic_fn(params, obs, action) ->
    Q(s, a)`` (a scalar). Build with :func:`continuous_expert_from_function`,
    :func:`continuous_expert_from_flax` or :func:`continuous_expert_from_numpy`."""

    critic_fn: Callable[[Any, jax.Array, jax.Array], jax.Array] | None = struct.field(
        pytree_node=False, default=None
    )
    obs_dim: int = struct.field(pytree_node=False, default=0)
    action_low: tuple[float, ...] = struct.field(pytree_node=False, default=())
    action_high: tuple[float, ...] = struct.field(pytree_node=False, default=())

    kind = "continuous"

    @property
    def action_dim(self) -> int:
        return len(self.action_low)

    @property
    def has_critic(self) -> bool:
        return self.critic_fn is not None

    def q_value(self, obs: jax.Array, action: jax.Array) -> jax.Array:
        """``Q(s, a)`` of ONE state and action; an error for an expert without a critic."""
        if self.critic_fn is None:
            raise GailjaxError(
                f"expert {self.name!r} has no critic Q(s, a); give one (critic=...) to the "
                "constructor, or use a setting that needs no action values"
            )
        return jnp.asarray(self.critic_fn(self.params, obs, action), jnp.float32).reshape(())


def _bounds(action_low, action_high) -> tuple[tuple[float, ...], tuple[float, ...]]:
    low = np.atleast_1d(np.asarray(action_low, np.float64))
    high = np.atleast_1d(np.asarray(action_high, np.float64))
    if low.ndim != 1 or low.shape != high.shape or low.size < 1:
        raise GailjaxError(
            f"action_low, action_high: expected two vectors of one shape (action_dim,), got "
            f"{low.shape} and {high.shape}"
        )
    if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high)) and np.all(low < high)):
        raise GailjaxError(
            f"action_low, action_high: expected finite bounds with low < high, got {low} .. {high}"
        )
    return tuple(map(float, low)), tuple(map(float, high))


def _make_continuous(
    action_fn, params, critic_fn, *, name, obs_dim, action_low, action_high, check=True
) -> ContinuousExpert:
    if isinstance(obs_dim, bool) or not isinstance(obs_dim, (int, np.integer)) or obs_dim < 1:
        raise GailjaxError(f"obs_dim: expected an integer >= 1, got {obs_dim!r}")
    low, high = _bounds(action_low, action_high)
    expert = ContinuousExpert(
        params=params,
        act_fn=_Clipped(action_fn, low, high),
        name=name,
        critic_fn=critic_fn,
        obs_dim=int(obs_dim),
        action_low=low,
        action_high=high,
    )
    if check:
        _probe_continuous(expert)
    return expert


def _probe_continuous(expert: ContinuousExpert) -> None:
    """Call the actor (and critic) once on a small batch at the boundary: shapes, finiteness."""
    probe = np.random.default_rng(0).uniform(-0.05, 0.05, (4, expert.obs_dim)).astype(np.float32)
    key = jax.random.key(0)
    try:
        actions = jax.vmap(lambda o: expert.act(o, key))(jnp.asarray(probe))
    except Exception as err:  # the user's function failed on a correctly shaped batch
        raise GailjaxError(
            f"expert {expert.name!r}: calling it on observations of shape ({expert.obs_dim},) "
            f"failed: {err}"
        ) from err
    if actions.shape != (4, expert.action_dim):
        raise GailjaxError(
            f"expert {expert.name!r}: expected an action of shape ({expert.action_dim},) per "
            f"state, got shape {tuple(actions.shape[1:])}"
        )
    if not bool(jnp.all(jnp.isfinite(actions))):
        raise GailjaxError(f"expert {expert.name!r}: returned a non-finite action {actions[0]}")
    if expert.critic_fn is not None:
        try:
            q = jax.vmap(expert.q_value)(jnp.asarray(probe), actions)
        except Exception as err:
            raise GailjaxError(
                f"expert {expert.name!r}: its critic failed on one state and action: {err}"
            ) from err
        if not bool(jnp.all(jnp.isfinite(q))):
            raise GailjaxError(f"expert {expert.name!r}: its critic returned non-finite Q {q}")


@dataclasses.dataclass(frozen=True)
class _PlainCritic:
    fn: Callable[[jax.Array, jax.Array], jax.Array]

    def __call__(self, params, obs, action):
        del params
        return self.fn(obs, action)


def continuous_expert_from_function(
    fn: Callable[[jax.Array], jax.Array],
    *,
    obs_dim: int,
    action_low,
    action_high,
    critic: Callable[[jax.Array, jax.Array], jax.Array] | None = None,
    name: str | None = None,
) -> ContinuousExpert:
    """A continuous expert from a pure, jittable ``fn(obs[obs_dim]) -> action[action_dim]``
    (clipped to ``[action_low, action_high]``) and optionally ``critic(obs, action) -> Q``."""
    if not callable(fn):
        raise GailjaxTypeError(f"fn: expected a callable obs -> action, got {type(fn).__name__}")
    if critic is not None and not callable(critic):
        raise GailjaxTypeError(f"critic: expected a callable (obs, action) -> Q, got {critic!r}")
    return _make_continuous(
        _PlainValues(fn),
        (),
        None if critic is None else _PlainCritic(critic),
        name=name or getattr(fn, "__name__", "expert"),
        obs_dim=obs_dim,
        action_low=action_low,
        action_high=action_high,
    )


@dataclasses.dataclass(frozen=True)
class _FlaxActor:
    module: Any

    def __call__(self, params, obs):
        return self.module.apply(params["actor"], obs)


@dataclasses.dataclass(frozen=True)
class _FlaxCritic:
    module: Any

    def __call__(self, params, obs, action):
        return self.module.apply(params["critic"], obs, action)


def continuous_expert_from_flax(
    actor,
    actor_params,
    *,
    obs_dim: int,
    action_low,
    action_high,
    critic=None,
    critic_params=None,
    name: str | None = None,
    check: bool = True,
) -> ContinuousExpert:
    """A continuous expert from a flax ``actor`` (``actor.apply(actor_params, obs) -> action``)
    and optionally a flax ``critic`` (``critic.apply(critic_params, obs, action) -> Q``).
    ``check=False`` skips the boundary probe (for traced params inside ``jit``)."""
    for arg, module in (("actor", actor), ("critic", critic)):
        if module is not None and not hasattr(module, "apply"):
            raise GailjaxTypeError(
                f"{arg}: expected a flax.linen Module, got {type(module).__name__}"
            )
    if (critic is None) != (critic_params is None):
        raise GailjaxError("critic, critic_params: give both or neither")
    params = {"actor": actor_params, "critic": critic_params}
    return _make_continuous(
        _FlaxActor(actor),
        params,
        None if critic is None else _FlaxCritic(critic),
        name=name or type(actor).__name__,
        obs_dim=obs_dim,
        action_low=action_low,
        action_high=action_high,
        check=check,
    )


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


def continuous_expert_from_numpy(
    fn: Callable[[np.ndarray], np.ndarray],
    *,
    obs_dim: int,
    action_low,
    action_high,
    critic: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
    name: str | None = None,
) -> ContinuousExpert:
    """A continuous expert from a host function on a batch ``fn(obs[B, obs_dim]) ->
    action[B, action_dim]`` (e.g. a PyTorch actor), and optionally ``critic(obs[B, obs_dim],
    action[B, action_dim]) -> Q[B]``; called through ``pure_callback``, once per step for all
    episodes."""
    if not callable(fn):
        raise GailjaxTypeError(f"fn: expected a callable obs batch -> actions, got {fn!r}")
    name = name or getattr(fn, "__name__", "numpy expert")
    low, _ = _bounds(action_low, action_high)
    actor = _NumpyValues(fn, int(obs_dim), len(low), name)
    actor.host(np.zeros((2, int(obs_dim)), np.float32))  # on the host: its own errors first
    return _make_continuous(
        actor,
        (),
        None if critic is None else _NumpyCritic(critic, name),
        name=name,
        obs_dim=obs_dim,
        action_low=action_low,
        action_high=action_high,
    )


def is_continuous(policy: Policy) -> bool:
    return isinstance(policy, ContinuousExpert)


def check_expert_for_env(expert: Policy, env) -> None:
    """An expert's observation size and action count (or box) must match the environment's."""
    if isinstance(expert, Expert) and env.continuous:
        raise GailjaxError(
            f"expert {expert.name!r} has discrete actions, but {env.name} has continuous "
            "actions; use a continuous expert (e.g. --expert zoo)"
        )
    if isinstance(expert, ContinuousExpert):
        if not env.continuous:
            raise GailjaxError(
                f"expert {expert.name!r} has continuous actions, but {env.name} has discrete "
                "actions"
            )
        if expert.obs_dim != env.obs_dim:
            raise GailjaxError(
                f"expert {expert.name!r} takes observations of size {expert.obs_dim}, but "
                f"{env.name} gives size {env.obs_dim}"
            )
        if (expert.action_low, expert.action_high) != (env.action_low, env.action_high):
            raise GailjaxError(
                f"expert {expert.name!r} acts in [{expert.action_low}, {expert.action_high}], "
                f"but {env.name}'s actions are in [{env.action_low}, {env.action_high}]"
            )
    elif isinstance(expert, Expert):
        if expert.obs_dim != env.obs_dim:
            raise GailjaxError(
                f"expert {expert.name!r} takes observations of size {expert.obs_dim}, but "
                f"{env.name} gives size {env.obs_dim}"
            )
        if expert.n_actions != env.n_actions:
            raise GailjaxError(
                f"expert {expert.name!r} has {expert.n_actions} actions, but {env.name} has "
                f"{env.n_actions}"
            )
    elif not isinstance(expert, Policy):
        raise GailjaxTypeError(
            f"expert: expected a gailjax Policy or Expert, got {type(expert).__name__}"
        )


# --- Built-in closed-form controllers -------------------------------------------------------------
# Simple, well-understood experts, so that every part of gailjax can be used and tested before
# any network is trained. Returns measured by `gailjax.metrics.evaluate` (see tests).


def cartpole_controller(obs: jax.Array) -> jax.Array:
    """Push toward the side the pole is falling to, with a little cart-centring.

    ``push right`` iff ``theta + 0.5 theta_dot + 0.01 x + 0.1 x_dot > 0``: a linear (PD) law
    that balances CartPole-v1 for the full 500 steps from every reset state we have tried.
    """
    x, x_dot, theta, theta_dot = obs[0], obs[1], obs[2], obs[3]
    return (theta + 0.5 * theta_dot + 0.01 * x + 0.1 * x_dot > 0).astype(jnp.int32)


def mountain_car_controller(obs: jax.Array) -> jax.Array:
    """Accelerate in the direction of motion (energy pumping): ``right`` iff velocity >= 0."""
    return jnp.where(obs[1] >= 0.0, 2, 0).astype(jnp.int32)


def acrobot_controller(obs: jax.Array) -> jax.Array:
    """Energy pumping: torque +1 iff the first joint's angular velocity is negative.

    (The torque acts on the second joint; against the first joint's swing is what pumps energy
    in the gymnax/gymnasium sign convention.)
    """
    return jnp.where(obs[4] < 0.0, 2, 0).astype(jnp.int32)


def pendulum_controller(obs: jax.Array) -> jax.Array:
    """Swing up by energy pumping, then balance with a PD law near the top.

    With ``theta = atan2(sin, cos)`` (0 upright) the dynamics are ``theta'' = 15 sin(theta) +
    3 u``, so ``E = theta'^2 / 2 + 15 cos(theta)`` is 15 at rest upright and ``dE/dt = 3 u
    theta'``: pump with ``u = 2 sign(theta' (15 - E))`` and, once ``cos(theta) > 0.85``,
    balance with ``u = -10 theta - 2 theta'`` (closed loop ``theta'' = -15 theta - 6 theta'``).
    """
    theta = jnp.arctan2(obs[1], obs[0])
    theta_dot = obs[2]
    energy = 0.5 * theta_dot**2 + 15.0 * jnp.cos(theta)
    pump = 2.0 * jnp.sign(theta_dot * (15.0 - energy) + 1e-6)
    balance = -10.0 * theta - 2.0 * theta_dot
    return jnp.clip(jnp.where(obs[0] > 0.85, balance, pump), -2.0, 2.0)[None]


def mountain_car_continuous_controller(obs: jax.Array) -> jax.Array:
    """Full force in the direction of motion (energy pumping): ``+1`` iff velocity >= 0."""
    return jnp.where(obs[1] >= 0.0, 1.0, -1.0)[None]


_CONTROLLERS = {
    "CartPole-v1": cartpole_controller,
    "MountainCar-v0": mountain_car_controller,
    "Acrobot-v1": acrobot_controller,
}
# continuous: (controller, observation size, action box)
_CONTINUOUS_CONTROLLERS = {
    "Pendulum-v1": (pendulum_controller, 3, (-2.0,), (2.0,)),
    "MountainCarContinuous-v0": (mountain_car_continuous_controller, 2, (-1.0,), (1.0,)),
}


def controller(env_name: str) -> Policy:
    """The built-in closed-form controller for a known environment, as a Policy (a
    :class:`ContinuousExpert` without a critic for the continuous environments)."""
    if env_name in _CONTINUOUS_CONTROLLERS:
        fn, obs_dim, low, high = _CONTINUOUS_CONTROLLERS[env_name]
        return continuous_expert_from_function(
            fn, obs_dim=obs_dim, action_low=low, action_high=high, name=f"{env_name} controller"
        )
    if env_name not in _CONTROLLERS:
        known = ", ".join([*_CONTROLLERS, *_CONTINUOUS_CONTROLLERS])
        raise GailjaxError(f"env: no built-in controller for {env_name!r}; available for {known}")
    fn = _CONTROLLERS[env_name]
    return from_function(fn, name=f"{env_name} controller")
