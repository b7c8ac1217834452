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
from flax import struct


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
        raise TypeError(f"fn: expected a callable obs -> action, got {type(fn).__name__}")
    return Policy(params=(), act_fn=_Plain(fn), name=name or getattr(fn, "__name__", "policy"))


def check_action(action: jax.Array, policy_name: str) -> jax.Array:
    """Trace-time check that a policy returned ONE integer action; returns it as int32."""
    if jnp.shape(action) != ():
        raise ValueError(
            f"policy {policy_name!r} returned an action of shape {jnp.shape(action)} for one "
            "observation; act_fn(params, obs, key) must return a scalar integer action "
            "(it is vmapped over episodes by the caller)"
        )
    dtype = jnp.result_type(action)
    if not jnp.issubdtype(dtype, jnp.integer):
        raise TypeError(
            f"policy {policy_name!r} returned an action of dtype {dtype}; actions must be "
            "integers (an index into the action space), e.g. jnp.argmax(q_values)"
        )
    return jnp.asarray(action, jnp.int32)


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
        raise ValueError(
            f"env: no built-in controller for {env_name!r}; available for {', '.join(_CONTROLLERS)}"
        )
    fn = _CONTROLLERS[env_name]
    return from_function(fn, name=f"{env_name} controller")
