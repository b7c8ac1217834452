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


def check_action(action: jax.Array, policy_name: str) -> jax.Array:
    """Trace-time check that a policy returned ONE integer action; returns it as int32."""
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


def check_expert_for_env(expert: Policy, env) -> None:
    """An expert's observation size and action count must match the environment's."""
    if isinstance(expert, Expert):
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


_CONTROLLERS = {
    "CartPole-v1": cartpole_controller,
    "MountainCar-v0": mountain_car_controller,
    "Acrobot-v1": acrobot_controller,
}


def controller(env_name: str) -> Policy:
    """The built-in closed-form controller for a known environment, as a Policy."""
    if env_name not in _CONTROLLERS:
        raise GailjaxError(
            f"env: no built-in controller for {env_name!r}; available for {', '.join(_CONTROLLERS)}"
        )
    fn = _CONTROLLERS[env_name]
    return from_function(fn, name=f"{env_name} controller")
