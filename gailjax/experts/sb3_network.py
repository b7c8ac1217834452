"""The network read from an SB3 file, as pure JAX: :class:`SB3Network` (layers, activation, how
to read the output, the critic, VecNormalize's statistics), its forward functions and the
gailjax Expert built from it. :mod:`gailjax.experts.sb3` reads the file into one."""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np

from gailjax.constructors import expert_from_function
from gailjax.policies import Expert

ACTIVATIONS = {
    "relu": jax.nn.relu,
    "tanh": jnp.tanh,
    "sigmoid": jax.nn.sigmoid,
    "elu": jax.nn.elu,
    "leaky_relu": jax.nn.leaky_relu,  # torch's default negative slope, 0.01, is jax's too
    "gelu": functools.partial(jax.nn.gelu, approximate=False),  # torch's default: exact erf
    "silu": jax.nn.silu,
    "softplus": jax.nn.softplus,
    "identity": lambda x: x,
}
# torch.nn class name -> our name
_TORCH_ACTIVATIONS = {
    "ReLU": "relu",
    "Tanh": "tanh",
    "Sigmoid": "sigmoid",
    "ELU": "elu",
    "LeakyReLU": "leaky_relu",
    "GELU": "gelu",
    "SiLU": "silu",
    "Softplus": "softplus",
    "Identity": "identity",
}
# SB3's default activation per policy family
_DEFAULT_ACTIVATION = {
    "dqn": "relu",
    "qrdqn": "relu",
    "actor_critic": "tanh",
    "sac": "relu",
    "td3": "relu",
}
_FAMILY_NAMES = {
    "dqn": "DQN",
    "qrdqn": "QR-DQN",
    "actor_critic": "PPO/A2C",
    "sac": "SAC",
    "td3": "TD3/DDPG",
}
# the families of each action space
_DISCRETE_FAMILIES = ("dqn", "qrdqn", "actor_critic")
_BOX_FAMILIES = ("sac", "td3", "actor_critic")


@dataclasses.dataclass(frozen=True)
class SB3Network:
    """What was read from an SB3 file: the layers, their activation and how to read the output."""

    family: str  # "dqn", "qrdqn", "actor_critic", "sac" or "td3" (TD3 and DDPG)
    algorithm: str  # "DQN", "QR-DQN", "PPO", "A2C", "SAC", "TD3", "DDPG" (or the family's name)
    layers: tuple[tuple[np.ndarray, np.ndarray], ...]  # (weight [out, in], bias [out]) in order
    activation: str
    action_width: int  # Discrete: the number of actions; a Box: the action's dimensions
    n_quantiles: int = 1
    obs_mean: np.ndarray | None = None  # VecNormalize: float32 [obs_dim]
    obs_std: np.ndarray | None = None  # sqrt(var + eps), float32 [obs_dim]
    clip_obs: float | None = None
    # a Box action space: its bounds (float32 [action_width]); None for Discrete actions
    action_low: np.ndarray | None = None
    action_high: np.ndarray | None = None
    squash: bool = False  # the action is unscale(tanh(output)), else the output clipped
    # SAC/TD3/DDPG: each Q-network's layers (qf0, qf1, ...), and how "the" Q is read from them
    critics: tuple[tuple[tuple[np.ndarray, np.ndarray], ...], ...] = ()
    critic_reduce: str = "first"  # "first": qf0 (TD3, DDPG); "min": over the critics (SAC)

    @property
    def obs_dim(self) -> int:
        return int(self.layers[0][0].shape[1])

    @property
    def continuous(self) -> bool:
        return self.action_low is not None

    @property
    def kind(self) -> str:
        if self.continuous:
            return "continuous"
        return "logits" if self.family == "actor_critic" else "q_values"

    def params(self) -> dict:
        """The network's parameters as a dict of jnp arrays (the traced half of the pair)."""
        params = _mlp_params(self.layers)
        if self.obs_mean is not None:
            params["obs_mean"] = jnp.asarray(self.obs_mean)
            params["obs_std"] = jnp.asarray(self.obs_std)
        if self.continuous:
            params["action_low"] = jnp.asarray(self.action_low)
            params["action_high"] = jnp.asarray(self.action_high)
        return params

    def critic_params(self) -> dict:
        """The critic's parameters: ``q_{i}`` per Q-network used, the observation statistics
        and the bounds (to scale the action)."""
        used = self.critics[:1] if self.critic_reduce == "first" else self.critics
        params = {f"q_{i}": _mlp_params(layers) for i, layers in enumerate(used)}
        for key in ("obs_mean", "obs_std", "action_low", "action_high"):
            value = getattr(self, key)
            if value is not None:
                params[key] = jnp.asarray(value)
        return params


def _mlp_params(layers) -> dict:
    return {
        f"layer_{i}": {"weight": jnp.asarray(w), "bias": jnp.asarray(b)}
        for i, (w, b) in enumerate(layers)
    }


def _normalised(params: dict, obs: jax.Array, clip_obs: float | None) -> jax.Array:
    """The observation as the network saw it in training (VecNormalize), float32."""
    x = jnp.asarray(obs, jnp.float32)
    if "obs_mean" in params:
        x = (x - params["obs_mean"]) / params["obs_std"]
        if clip_obs is not None:
            x = jnp.clip(x, -clip_obs, clip_obs)
    return x


def _mlp(params: dict, x: jax.Array, activation: str) -> jax.Array:
    """``x_{k+1} = act(W_k x_k + b_k)`` for every layer but the last, which is linear."""
    act = ACTIVATIONS[activation]
    n_layers = sum(1 for k in params if k.startswith("layer_"))
    for i in range(n_layers):
        layer = params[f"layer_{i}"]
        x = layer["weight"] @ x + layer["bias"]
        if i < n_layers - 1:
            x = act(x)
    return x


def network_values(
    params: dict,
    obs: jax.Array,
    *,
    activation: str,
    family: str,
    n_actions: int,
    n_quantiles: int,
    clip_obs: float | None,
) -> jax.Array:
    """The action values of ONE observation: normalise (VecNormalize), then the MLP.

    ``x_{k+1} = act(W_k x_k + b_k)`` for every layer but the last; DQN's and the actor-critic's
    last layer is linear (the actor-critic's ``policy_net`` layers all take the activation and
    ``action_net`` is the last layer). QR-DQN's output ``[n_quantiles * n_actions]`` is read
    as ``[n_quantiles, n_actions]`` (SB3's ``view``) and averaged over quantiles.
    """
    x = _mlp(params, _normalised(params, obs, clip_obs), activation)
    if family == "qrdqn":
        x = x.reshape(n_quantiles, n_actions).mean(axis=0)
    return x


def network_action(
    params: dict, obs: jax.Array, *, activation: str, squash: bool, clip_obs: float | None
) -> jax.Array:
    """The action ``predict(deterministic=True)`` gives for ONE observation of a Box model:
    ``low + (tanh(out) + 1) (high - low) / 2`` (SB3's ``unscale_action``) where the policy
    squashes (SAC, TD3, DDPG, gSDE with ``squash_output``), else the network's output (PPO's and
    A2C's mean), which the expert clips to the box as ``BasePolicy.predict`` does."""
    x = _mlp(params, _normalised(params, obs, clip_obs), activation)
    if squash:
        low, high = params["action_low"], params["action_high"]
        x = low + 0.5 * (jnp.tanh(x) + 1.0) * (high - low)
    return x


def network_q(
    params: dict,
    obs: jax.Array,
    action: jax.Array,
    *,
    activation: str,
    clip_obs: float | None,
) -> jax.Array:
    """``Q(s, a)`` of ONE state and the environment's action: each Q-network on ``[obs,
    scale(a)]`` with ``scale(a) = 2 (a - low) / (high - low) - 1`` (SB3's ``scale_action``),
    then their minimum (SAC's params hold every Q-network, TD3's and DDPG's only ``qf0``)."""
    x = _normalised(params, obs, clip_obs)
    low, high = params["action_low"], params["action_high"]
    scaled = 2.0 * ((jnp.asarray(action, jnp.float32) - low) / (high - low)) - 1.0
    x = jnp.concatenate([x, jnp.reshape(scaled, low.shape)])
    n_critics = sum(1 for k in params if k.startswith("q_"))
    qs = [_mlp(params[f"q_{i}"], x, activation)[0] for i in range(n_critics)]
    return functools.reduce(jnp.minimum, qs)


def _box_expert(network: SB3Network, name: str) -> Expert:
    action = functools.partial(
        network_action,
        network.params(),
        activation=network.activation,
        squash=network.squash,
        clip_obs=network.clip_obs,
    )
    critic = None
    if network.critics:
        critic = functools.partial(
            network_q,
            network.critic_params(),
            activation=network.activation,
            clip_obs=network.clip_obs,
        )
    return expert_from_function(
        action,
        obs_dim=network.obs_dim,
        action_low=tuple(map(float, network.action_low)),
        action_high=tuple(map(float, network.action_high)),
        critic=critic,
        name=name,
    )


def _discrete_expert(network: SB3Network, name: str) -> Expert:
    values = functools.partial(
        network_values,
        network.params(),
        activation=network.activation,
        family=network.family,
        n_actions=network.action_width,
        n_quantiles=network.n_quantiles,
        clip_obs=network.clip_obs,
    )
    return expert_from_function(
        values,
        obs_dim=network.obs_dim,
        n_actions=network.action_width,
        kind=network.kind,
        name=name,
    )
