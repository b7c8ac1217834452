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
import warnings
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
    if not callable(fn):
        raise GailjaxTypeError(
            f"fn: expected a callable obs -> action values, got {type(fn).__name__}"
        )
    if critic is not None and not callable(critic):
        raise GailjaxTypeError(f"critic: expected a callable (obs, action) -> Q, got {critic!r}")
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
    n_actions: int  # the output's width: action values, or a box's dimensions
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
    if not callable(fn):
        raise GailjaxTypeError(
            f"fn: expected a callable obs batch -> values, got {type(fn).__name__}"
        )
    if critic is not None and not callable(critic):
        raise GailjaxTypeError(f"critic: expected a callable (obs, action) -> Q, got {critic!r}")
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
    """The built-in closed-form controller for a known environment, as a Policy (an
    :class:`Expert` of a box without a critic for the continuous environments)."""
    if env_name in _CONTINUOUS_CONTROLLERS:
        fn, obs_dim, low, high = _CONTINUOUS_CONTROLLERS[env_name]
        return expert_from_function(
            fn, obs_dim=obs_dim, action_low=low, action_high=high, name=f"{env_name} controller"
        )
    if env_name not in _CONTROLLERS:
        known = ", ".join([*_CONTROLLERS, *_CONTINUOUS_CONTROLLERS])
        raise GailjaxError(f"env: no built-in controller for {env_name!r}; available for {known}")
    fn = _CONTROLLERS[env_name]
    return from_function(fn, name=f"{env_name} controller")
