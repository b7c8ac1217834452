"""The policy contract, and the built-in closed-form controllers (an Expert from your own code:
:mod:`gailjax.constructors`).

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

from gailjax import spaces
from gailjax.errors import GailjaxError, GailjaxTypeError
from gailjax.spaces import NONFINITE_ACTION as NONFINITE_ACTION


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


def check_action(action: jax.Array, policy_name: str, space=None) -> jax.Array:
    """Trace-time check that a policy returned ONE action of ``space`` (an
    :mod:`gailjax.spaces` space; None: an integer index), as the space's dtype."""
    return (spaces.INDEX if space is None else space).check_action(action, policy_name)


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


# --- Experts: policies that also say what they know beyond their action -------------------------

VALUE_KINDS = ("q_values", "logits", "probabilities")
# the last exception each host (numpy) expert raised inside a callback, by expert name
_HOST_ERRORS: dict[str, str] = {}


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


def acts_for_an_expert(policy: Policy) -> bool:
    """Whether ``policy`` acts through an expert's act_fn (an expert, or a mixture with one):
    the only policies whose ``NONFINITE_ACTION`` means "no action" (NaN or inf values)."""

    def expert_act(act_fn) -> bool:
        if isinstance(act_fn, _MixtureAct):
            return expert_act(act_fn.first) or expert_act(act_fn.second)
        return isinstance(act_fn, spaces.EXPERT_ACT_FNS)

    return expert_act(policy.act_fn)


def check_labels(policy: Policy, actions, valid=None, space=None) -> None:
    """Raise if ``policy`` gave no action in a (valid) state: an expert whose values were NaN
    or inf (the space's :meth:`~gailjax.spaces.Discrete.missing`), or another policy whose
    action is NaN or inf (:meth:`~gailjax.spaces.Discrete.not_finite`; its ``-1`` is an action
    outside the space, for the caller's range check). ``space`` None: the policy's, else an
    index."""
    space = space or getattr(policy, "action_space", None) or spaces.INDEX
    actions = np.asarray(actions)
    expert = acts_for_an_expert(policy)
    missing = np.asarray(space.missing(actions) if expert else space.not_finite(actions))
    if valid is not None:
        missing &= np.asarray(valid, bool)
    if not missing.any():
        return
    if expert:
        raise GailjaxError(nonfinite_message(policy, int(missing.sum())))
    raise GailjaxError(
        f"policy {policy.name!r} returned a NaN or inf action in {int(missing.sum())} state(s) "
        "met during a rollout or labelling; a policy's actions must be finite"
    )


@struct.dataclass
class Expert(spaces.ReadsItsSpace, Policy):
    """A policy of an action space that may know more than its action, for one state.

    - ``values_fn(params, obs) -> [n_actions]``: action values of a
      :class:`~gailjax.spaces.Discrete` expert; the action is their argmax. ``kind`` says what
      they are: ``"q_values"`` (a DQN), ``"logits"`` or ``"probabilities"`` (a policy-gradient
      agent). A :class:`~gailjax.spaces.Box` expert has none (``kind="continuous"``): its
      function gives the action, clipped to the box.
    - ``critic_fn(params, obs, action) -> Q(s, a)`` (a scalar), where the expert has a critic
      (TD3, SAC): VIPER's weights and GAIL's costs on continuous actions use it.

    Build experts with :func:`expert_from_function`, :func:`expert_from_flax`,
    :func:`expert_from_numpy`, :func:`~gailjax.experts.expert_from_sb3` or
    :func:`~gailjax.experts.zoo_expert`, for either space.
    """

    values_fn: Callable[[Any, jax.Array], jax.Array] | None = struct.field(
        pytree_node=False, default=None
    )
    critic_fn: Callable[[Any, jax.Array, jax.Array], jax.Array] | None = struct.field(
        pytree_node=False, default=None
    )
    kind: str = struct.field(pytree_node=False, default="q_values")
    action_space: Any = struct.field(pytree_node=False, default=None)
    obs_dim: int = struct.field(pytree_node=False, default=0)

    @property
    def has_values(self) -> bool:
        return self.values_fn is not None

    @property
    def has_critic(self) -> bool:
        return self.critic_fn is not None

    def values(self, obs: jax.Array) -> jax.Array:
        if self.values_fn is None:
            raise GailjaxError(
                f"expert {self.name!r} has no action values (its actions are continuous); use a "
                "setting that needs none, or its critic"
            )
        return self.values_fn(self.params, obs)

    def action_probabilities(self, obs: jax.Array) -> jax.Array:
        """``P(a|s)``: the probabilities as given, or the softmax of logits or Q-values."""
        values = self.values(obs)
        if self.kind == "probabilities":
            return values
        return jax.nn.softmax(values)

    def q_value(self, obs: jax.Array, action: jax.Array) -> jax.Array:
        """``Q(s, a)`` of ONE state and action; an error for an expert without a critic."""
        if self.critic_fn is None:
            raise GailjaxError(
                f"expert {self.name!r} has no critic Q(s, a); give one (critic=...) to the "
                "constructor, or use a setting that needs no action values"
            )
        return jnp.asarray(self.critic_fn(self.params, obs, action), jnp.float32).reshape(())


# Deprecated alias (one release): continuous experts are Experts of a Box space.
ContinuousExpert = Expert


def check_expert_for_env(expert: Policy, env) -> None:
    """An expert's observation size and action space must match the environment's."""
    if not isinstance(expert, Policy):
        raise GailjaxTypeError(
            f"expert: expected a gailjax Policy or Expert, got {type(expert).__name__}"
        )
    if not isinstance(expert, Expert):
        return
    env.action_space.check_same_kind(expert.action_space, expert.name, env.name)
    if expert.obs_dim != env.obs_dim:
        raise GailjaxError(
            f"expert {expert.name!r} takes observations of size {expert.obs_dim}, but "
            f"{env.name} gives size {env.obs_dim}"
        )
    env.action_space.check_same(expert.action_space, expert.name, env.name)


# --- Built-in closed-form controllers -------------------------------------------------------------
# Simple, well-understood experts, so that every part of gailjax can be used and tested before
# any network is trained. Returns measured by `gailjax.metrics.episode_returns` (see tests).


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
    """The built-in closed-form controller for a known environment, as a Policy (an
    :class:`Expert` of a box without a critic for the continuous environments)."""
    if env_name in _CONTINUOUS_CONTROLLERS:
        fn, obs_dim, low, high = _CONTINUOUS_CONTROLLERS[env_name]
        from gailjax.constructors import expert_from_function

        return expert_from_function(
            fn, obs_dim=obs_dim, action_low=low, action_high=high, name=f"{env_name} controller"
        )
    if env_name not in _CONTROLLERS:
        known = ", ".join([*_CONTROLLERS, *_CONTINUOUS_CONTROLLERS])
        raise GailjaxError(f"env: no built-in controller for {env_name!r}; available for {known}")
    fn = _CONTROLLERS[env_name]
    return from_function(fn, name=f"{env_name} controller")


# the constructors of an Expert from your own code live in gailjax.constructors (they build on
# the contract above), imported on first use; their names stay names of this module
_CONSTRUCTORS = (
    "expert_from_function",
    "expert_from_flax",
    "expert_from_numpy",
    "continuous_expert_from_function",
    "continuous_expert_from_flax",
    "continuous_expert_from_numpy",
)


def __getattr__(name: str):
    if name in _CONSTRUCTORS:
        from gailjax import constructors

        return getattr(constructors, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
