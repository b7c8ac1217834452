"""Stable-Baselines3 experts without PyTorch: an SB3 ``.zip`` becomes a pure JAX network.

An SB3 model file is a zip holding ``data`` (JSON: spaces, policy class, policy kwargs) and
``policy.pth`` (the policy's ``state_dict``, a PyTorch pickle). We read the weights with a
restricted unpickler (:mod:`gailjax.experts.safe_pickle`: no code from the file runs), take the
layer sizes from the weights themselves, and the activation from ``data`` where it is plain
JSON. Supported: MlpPolicy of

- ``DQN``:  ``q = q_net(obs)``, an MLP ``Linear, act, ..., Linear``; values are Q-values;
- ``QR-DQN`` (sb3-contrib): the same MLP outputs ``n_quantiles x n_actions`` quantiles; the
  Q-value of an action is the mean of its quantiles, as QR-DQN's own ``predict``;
- ``PPO`` / ``A2C``: ``logits = action_net(policy_net(obs))``, where ``policy_net`` is
  ``(Linear, act)*`` (after an older SB3's ``shared_net``); values are the raw logits (their
  softmax is the policy, their argmax ``predict(deterministic=True)``).

and of a ``Box`` action space (one dimension or more, finite bounds read from ``data``), the
action that ``predict(deterministic=True)`` gives, which is a box expert's function here:

- ``SAC``: ``mean = mu(latent_pi(obs))``, the action ``unscale(tanh(mean))`` (the mode of SAC's
  squashed Gaussian; ``log_std`` is not needed), where ``unscale(a) = low + (a + 1) (high - low)
  / 2`` is SB3's ``policy.unscale_action``; gSDE (``use_sde``) is refused;
- ``TD3`` / ``DDPG``: ``mu`` is ``(Linear, act)*, Linear, Tanh``; the action ``unscale(mu(obs))``;
- ``PPO`` / ``A2C``: the Gaussian's mean ``action_net(policy_net(obs))`` clipped to the box (as
  ``BasePolicy.predict``'s ``np.clip``; ``log_std`` is ignored), or with gSDE and
  ``squash_output=True`` ``unscale(tanh(mean))``.

SAC, TD3 and DDPG carry their critic, SB3's ``ContinuousCritic``: ``Q_i(s, a) = qf_i([obs,
scale(a)])``, an MLP on the observation (normalised, as the actor sees it) beside the action
scaled to ``[-1, 1]`` (``policy.scale_action``; the replay buffer holds scaled actions, so that is
what the critic was trained on). The expert's critic ``Q(s, a)`` takes the environment's action
and is the Q that the algorithm's own actor maximises: for TD3 and DDPG ``qf0`` alone (their actor
loss is ``-critic.q1_forward(obs, actor(obs))``), for SAC the minimum over its twin critics (its
actor loss takes ``min_i Q_i``). VIPER's weights and GAIL's costs read this critic.

With a ``vecnormalize.pkl`` the network sees SB3's normalised observation
``clip((obs - mean) / sqrt(var + eps), -clip_obs, clip_obs)``, so the expert takes the
environment's raw observations. The network is a plain function of its params, inside
``jit`` like any gailjax expert: rollouts need no host callback.

This module reads the file (the zip, its data JSON, the weights, VecNormalize);
:mod:`gailjax.experts.sb3_network` holds the network it reads into and the Expert built from it.
"""

from __future__ import annotations

import dataclasses
import json
import re
import zipfile
from pathlib import Path

import numpy as np

from gailjax.errors import GailjaxError, GailjaxFileNotFoundError
from gailjax.experts import safe_pickle
from gailjax.experts.sb3_network import (
    _BOX_FAMILIES,
    _DEFAULT_ACTIVATION,
    _DISCRETE_FAMILIES,
    _FAMILY_NAMES,
    _TORCH_ACTIVATIONS,
    ACTIVATIONS,
    SB3Network,
    _box_expert,
    _discrete_expert,
    network_action,
    network_q,
    network_values,
)
from gailjax.experts.torch_state import read_torch_state
from gailjax.experts.vecnormalize import Inert, read_vecnormalize
from gailjax.policies import Expert, check_expert_for_env

__all__ = [
    "ACTIVATIONS",
    "SB3Network",
    "expert_from_sb3",
    "network_action",
    "network_q",
    "network_values",
    "read_sb3",
]


def expert_from_sb3(
    path: str | Path,
    *,
    vecnormalize: str | Path | None = None,
    activation: str | None = None,
    env=None,
    name: str | None = None,
) -> Expert:
    """An SB3 MlpPolicy ``.zip`` as a gailjax Expert: ``DQN``, ``QR-DQN``, ``PPO`` or ``A2C`` of
    Discrete actions (action values), or ``SAC``, ``TD3``, ``DDPG``, ``PPO`` or ``A2C`` of a Box
    (the action of ``predict(deterministic=True)``; SAC, TD3 and DDPG with their critic, see the
    module's docstring for which Q).

    Args:
      path: the file ``model.save`` wrote (SB3 with gymnasium, or an older one with gym).
      vecnormalize: the ``VecNormalize.save`` file of the training environment, if it had one;
        the expert then normalises the raw observations it is given, as SB3 did in training.
      activation: the hidden layers' activation (``relu``, ``tanh``, ...), needed only where the
        file does not say it in plain JSON (a custom activation class); it must agree with the
        file where the file does say it.
      env: an environment name or EnvSpec; if given, the model's observation size and action
        space (count, or box and bounds) are checked against it.
    Raises:
      GailjaxError naming the file: what is unsupported (CNN policies, Dict observations,
      MultiDiscrete actions, SAC with gSDE, ...) or damaged, and a pickle that asks for anything
      but tensors.
    """
    network = read_sb3(path, vecnormalize=vecnormalize, activation=activation)
    name = name or f"SB3 {network.algorithm} expert {Path(path).name}"
    if network.continuous:
        expert = _box_expert(network, name)
    else:
        expert = _discrete_expert(network, name)
    if env is not None:
        from gailjax import envs as envs_lib

        check_expert_for_env(expert, envs_lib.make(env))
    return expert


def read_sb3(
    path: str | Path, *, vecnormalize: str | Path | None = None, activation: str | None = None
) -> SB3Network:
    """Read an SB3 model zip (and optionally its VecNormalize file) into an :class:`SB3Network`.

    Long because it reads the file's parts in the order they depend on each other (spaces,
    layers, the action box, the family's output, VecNormalize), each check naming the file."""
    path = Path(path)
    data, state = _read_model_zip(path)
    source = str(path)
    n_actions = _check_spaces(data, source)
    family, layers = _layers(state, source)
    box = _box_bounds(data, source) if _space_type(data.get("action_space")) == "Box" else None
    if box is not None and family not in _BOX_FAMILIES:
        raise GailjaxError(
            f"{source}: a {_FAMILY_NAMES[family]} network with a Box action space (damaged file?)"
        )
    if box is None and "log_std" in state:
        raise GailjaxError(
            f"{source}: the policy has a log_std (a Gaussian policy of continuous actions), "
            "but its data JSON names no Box action space (damaged file?)"
        )
    if box is None and family not in _DISCRETE_FAMILIES:
        raise GailjaxError(
            f"{source}: a {_FAMILY_NAMES[family]} network needs a Box action space, and its "
            "data JSON names none (damaged file?)"
        )
    algorithm = _algorithm(data, family)
    obs_dim = int(layers[0][0].shape[1])
    shape = _space_shape(data.get("observation_space"))
    if shape is not None and tuple(shape) != (obs_dim,):
        raise GailjaxError(
            f"{source}: its observation space has shape {tuple(shape)} but the first layer "
            f"takes {obs_dim} inputs (damaged file?)"
        )
    n_out = int(layers[-1][0].shape[0])
    if box is not None:
        network = _box_network(data, state, family, algorithm, layers, box, source, activation)
        if vecnormalize is not None:
            network = _with_vecnormalize(network, Path(vecnormalize))
        return network
    n_quantiles = 1
    if family == "qrdqn":
        if n_actions is None or n_out % n_actions:
            raise GailjaxError(
                f"{source}: QR-DQN's last layer has {n_out} outputs, not a multiple of the "
                f"action count {n_actions}"
            )
        n_quantiles = n_out // n_actions
        kwargs_quantiles = _policy_kwargs(data).get("n_quantiles")
        if kwargs_quantiles is not None and int(kwargs_quantiles) != n_quantiles:
            raise GailjaxError(
                f"{source}: policy_kwargs say {kwargs_quantiles} quantiles, the weights "
                f"{n_quantiles}"
            )
    else:
        if n_actions is not None and n_out != n_actions:
            raise GailjaxError(
                f"{source}: the last layer has {n_out} outputs but the action space has "
                f"{n_actions} actions"
            )
        n_actions = n_out
    network = SB3Network(
        family=family,
        algorithm=algorithm,
        layers=tuple(layers),
        activation=_activation(data, family, activation, source),
        action_width=int(n_actions),
        n_quantiles=n_quantiles,
    )
    if vecnormalize is not None:
        network = _with_vecnormalize(network, Path(vecnormalize))
    return network


# --- the zip and its data JSON ---------------------------------------------------------------


def _read_model_zip(path: Path) -> tuple[dict, dict[str, np.ndarray]]:
    if not path.is_file():
        raise GailjaxFileNotFoundError(f"expert: no such SB3 model file {path}")
    # each member is checked against its limit by its header's size before it is decompressed
    source = str(path)
    try:
        with path.open("rb") as handle, safe_pickle.open_zip(handle, source) as archive:
            names = set(archive.namelist())
            missing = [n for n in ("data", "policy.pth") if n not in names]
            if missing:
                raise GailjaxError(
                    f"{path}: not a Stable-Baselines3 model file (the zip has no "
                    f"{' or '.join(missing)}; SB3's model.save writes both)"
                )
            data_bytes = safe_pickle.read_member(
                archive, "data", safe_pickle.MAX_JSON_BYTES, source, "'data' entry"
            )
            pth = safe_pickle.read_member(
                archive, "policy.pth", safe_pickle.max_policy_bytes(), source, "policy.pth"
            )
    except (zipfile.BadZipFile, EOFError) as err:
        raise GailjaxError(
            f"{path}: not a Stable-Baselines3 model file (not a zip: {err}); pass the .zip "
            "that model.save wrote"
        ) from err
    try:
        data = json.loads(data_bytes)
    except ValueError as err:  # JSONDecodeError, UnicodeDecodeError, an integer of 4300+ digits
        raise GailjaxError(f"{path}: its 'data' entry is not JSON ({err})") from err
    except RecursionError as err:
        raise GailjaxError(f"{path}: its 'data' entry is not JSON (nested too deep)") from err
    if not isinstance(data, dict):
        raise GailjaxError(f"{path}: its 'data' entry is not a JSON object")
    state = read_torch_state(pth, source=f"{path} (policy.pth)")
    return data, state


def _space_type(space) -> str:
    """The space's class name from SB3's ``:type:`` repr, e.g. ``"<class
    'gymnasium.spaces.box.Box'>"`` (or ``gym.spaces.box.Box`` in older files) -> ``"Box"``."""
    if not isinstance(space, dict):
        return ""
    match = re.search(r"'([\w.]+)'", str(space.get(":type:", "")))
    return match.group(1).rsplit(".", 1)[-1] if match else ""


def _space_shape(space):
    if not isinstance(space, dict):
        return None
    for key in ("_shape", "shape"):  # "shape" in files of old gym versions
        shape = space.get(key)
        if isinstance(shape, list) and all(isinstance(s, int) for s in shape):
            return shape
    return None


def _check_spaces(data: dict, source: str) -> int | None:
    """Refuse what gailjax cannot run; the action count where the file says it."""
    obs_space, action_space = data.get("observation_space"), data.get("action_space")
    obs_type, action_type = _space_type(obs_space), _space_type(action_space)
    if obs_type in ("Dict", "Tuple"):
        raise GailjaxError(
            f"{source}: {obs_type} observations (a MultiInputPolicy) are not supported; gailjax "
            "needs a flat Box observation (an MlpPolicy)"
        )
    if obs_type and obs_type != "Box":
        raise GailjaxError(
            f"{source}: {obs_type} observations are not supported; gailjax needs a flat Box "
            "observation (an MlpPolicy)"
        )
    shape = _space_shape(obs_space)
    if shape is not None and len(shape) != 1:
        raise GailjaxError(
            f"{source}: observations of shape {tuple(shape)} (images, a CnnPolicy) are not "
            "supported; gailjax needs flat vector observations (an MlpPolicy)"
        )
    if action_type and action_type not in ("Discrete", "Box"):
        raise GailjaxError(
            f"{source}: {action_type} actions are not supported; gailjax needs a Discrete "
            "or a Box action space"
        )
    if action_type != "Discrete":
        return None  # a Box: _box_bounds reads it
    try:
        n = int(action_space.get("n"))  # a string in gymnasium files, an int in old gym ones
        start = int(action_space.get("start", 0) or 0)
    except (TypeError, ValueError) as err:
        raise GailjaxError(f"{source}: cannot read the action count ({err})") from err
    if start != 0:
        raise GailjaxError(
            f"{source}: a Discrete action space starting at {start} is not supported "
            "(gailjax actions are 0 .. n-1)"
        )
    return n


def _box_bounds(data: dict, source: str) -> tuple[np.ndarray, np.ndarray]:
    """A Box action space's ``(low, high)``, float32 ``[action_dim]``, from the data JSON: SB3
    writes each as the array's ``str`` (e.g. ``"[-2.]"``, ``"[-1. -1.  1.]"``); the exact
    space is only in its ``:serialized:`` pickle, which gailjax does not unpickle."""
    space = data["action_space"]
    shape = _space_shape(space)
    if shape is not None and len(shape) != 1:
        raise GailjaxError(
            f"{source}: a Box action space of shape {tuple(shape)} is not supported; gailjax "
            "needs a flat vector of actions"
        )
    bounds = []
    for key in ("low", "high"):
        raw = space.get(key)
        try:
            if isinstance(raw, str):
                text = raw.strip()
                if not (text.startswith("[") and text.endswith("]")) or "..." in text:
                    raise ValueError(f"{raw!r} is not a printed vector")
                values = [float(v) for v in text[1:-1].split()]
            elif isinstance(raw, list):
                values = [float(v) for v in raw]
            elif isinstance(raw, (int, float)) and not isinstance(raw, bool):
                values = [float(raw)] * (shape[0] if shape else 1)
            else:
                raise ValueError(f"no {key!r} entry" if raw is None else f"{raw!r}")
        except (TypeError, ValueError, OverflowError) as err:
            raise GailjaxError(
                f"{source}: cannot read the Box action space's {key} from its data JSON ({err})"
            ) from err
        bounds.append(np.asarray(values, np.float32))
    low, high = bounds
    if low.ndim != 1 or low.shape != high.shape or low.size == 0:
        raise GailjaxError(
            f"{source}: the Box action space's low {low.shape} and high {high.shape} are not "
            "two vectors of one length"
        )
    if shape is not None and tuple(shape) != low.shape:
        raise GailjaxError(
            f"{source}: the Box action space has shape {tuple(shape)} but {low.size} bounds"
        )
    if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high)) and np.all(low < high)):
        raise GailjaxError(
            f"{source}: the Box action space's bounds {low} .. {high} are not finite with low "
            "< high; gailjax needs a bounded box"
        )
    return low, high


def _box_network(data, state, family, algorithm, layers, box, source, activation) -> SB3Network:
    """An SB3Network of a Box action space: its actor's layers, bounds, squashing and critic."""
    low, high = box
    action_dim, obs_dim = int(low.size), int(layers[0][0].shape[1])
    n_out = int(layers[-1][0].shape[0])
    if n_out != action_dim:
        raise GailjaxError(
            f"{source}: the actor's last layer has {n_out} outputs but the Box action space "
            f"has {action_dim} dimensions"
        )
    if family == "sac" and (data.get("use_sde") or _policy_kwargs(data).get("use_sde")):
        raise GailjaxError(
            f"{source}: SAC with gSDE (use_sde=True) is not supported; gailjax reads SAC "
            "models trained without it"
        )
    critics: list = []
    if family in ("sac", "td3"):
        critics = _critics(state, obs_dim + action_dim, source)
    if family == "actor_critic":
        squash = _policy_kwargs(data).get("squash_output") is True  # only with gSDE
    else:
        squash = True  # SAC's squashed Gaussian, TD3's tanh
    return SB3Network(
        family=family,
        algorithm=algorithm,
        layers=tuple(layers),
        activation=_activation(data, family, activation, source),
        action_width=action_dim,
        action_low=low,
        action_high=high,
        squash=squash,
        critics=tuple(tuple(c) for c in critics),
        critic_reduce="min" if family == "sac" else "first",
    )


def _critics(state: dict, n_inputs: int, source: str) -> list:
    """The ContinuousCritic's Q-networks ``critic.qf0``, ``critic.qf1``, ... (not the targets),
    each an MLP from ``obs_dim + action_dim`` inputs to one Q-value."""
    critics = []
    while any(k.startswith(f"critic.qf{len(critics)}.") for k in state):
        prefix = f"critic.qf{len(critics)}"
        layers = _checked(_sequential(state, prefix, source), source, prefix)
        if layers[0][0].shape[1] != n_inputs or layers[-1][0].shape[0] != 1:
            raise GailjaxError(
                f"{source}: {prefix} maps {layers[0][0].shape[1]} inputs to "
                f"{layers[-1][0].shape[0]} outputs; SB3's critic maps observation + action "
                f"({n_inputs}) to one Q-value"
            )
        critics.append(layers)
    if not critics:
        names = ", ".join(sorted(k for k in state if k.startswith("critic"))[:4]) or "none"
        raise GailjaxError(
            f"{source}: no SB3 ContinuousCritic (critic.qf0.*) among its weights (critic "
            f"weights: {names}); a TQC or another critic is not supported"
        )
    return critics


def _policy_kwargs(data: dict) -> dict:
    kwargs = data.get("policy_kwargs")
    return kwargs if isinstance(kwargs, dict) else {}


def _algorithm(data: dict, family: str) -> str:
    if family == "actor_critic":
        # what SB3 saves of each algorithm's own settings
        if "clip_range" in data:
            return "PPO"
        if "cg_max_steps" in data:
            return "TRPO"
        if "gae_lambda" in data:
            return "A2C"
    if family == "td3":  # DDPG is TD3 with one critic and neither delay nor target noise
        if data.get("policy_delay") == 1 and data.get("target_noise_clip") == 0:
            return "DDPG"
        if "policy_delay" in data:
            return "TD3"
    return _FAMILY_NAMES[family]


def _activation(data: dict, family: str, override: str | None, source: str) -> str:
    """From ``policy_kwargs`` (SB3 writes a non-JSON dict's entries as their repr, e.g.
    ``"<class 'torch.nn.modules.activation.Tanh'>"``), else SB3's default for the family."""
    if override is not None:
        override = str(override).lower()
        if override not in ACTIVATIONS:
            raise GailjaxError(f"activation: {override!r} is not one of {', '.join(ACTIVATIONS)}")
    kwargs = _policy_kwargs(data)
    if "activation_fn" not in kwargs:
        if override is not None:
            return override
        return _DEFAULT_ACTIVATION[family]
    raw = kwargs["activation_fn"]
    match = re.fullmatch(r"<class 'torch\.nn\.modules\.activation\.(\w+)'>", str(raw))
    found = _TORCH_ACTIVATIONS.get(match.group(1)) if match else None
    if found is None:
        if override is not None:
            return override
        raise GailjaxError(
            f"{source}: its activation is {raw!r}, which gailjax cannot read from the file "
            f"(only as a pickled object); pass it yourself: activation= one of "
            f"{', '.join(ACTIVATIONS)} (the function that class computes)"
        )
    if override is not None and override != found:
        raise GailjaxError(
            f"{source}: the file says the activation is {found} ({raw}), but activation="
            f"{override!r} was given; drop the override"
        )
    return found


# --- the weights -------------------------------------------------------------------------------


def _sequential(state: dict, prefix: str, source: str) -> list[tuple[np.ndarray, np.ndarray]]:
    """The Linear layers of the ``nn.Sequential`` at ``prefix`` in index order."""
    pattern = re.compile(re.escape(prefix) + r"\.(\d+)\.(weight|bias)")
    found: dict[int, dict[str, np.ndarray]] = {}
    for key, value in state.items():
        match = pattern.fullmatch(key)
        if match:
            found.setdefault(int(match.group(1)), {})[match.group(2)] = value
    layers = []
    for index in sorted(found):
        entry = found[index]
        if "weight" not in entry or "bias" not in entry:
            raise GailjaxError(f"{source}: layer {prefix}.{index} lacks its weight or bias")
        layers.append((entry["weight"], entry["bias"]))
    return layers


def _linear(state: dict, prefix: str, source: str) -> list[tuple[np.ndarray, np.ndarray]]:
    if f"{prefix}.weight" not in state:
        return []
    if f"{prefix}.bias" not in state:
        raise GailjaxError(f"{source}: {prefix} has a weight but no bias")
    return [(state[f"{prefix}.weight"], state[f"{prefix}.bias"])]


def _layers(state: dict, source: str) -> tuple[str, list[tuple[np.ndarray, np.ndarray]]]:
    """The policy family and its Linear layers, from the state dict's names and shapes."""
    extractor = sorted(k for k in state if "features_extractor." in k)
    if extractor:
        raise GailjaxError(
            f"{source}: the policy has a features extractor with weights ({extractor[0]}, ...: "
            "a CnnPolicy or a custom extractor); only MlpPolicy models are supported"
        )
    if any(k.startswith("q_net.q_net.") for k in state):
        family, layers = "dqn", _sequential(state, "q_net.q_net", source)
    elif any(k.startswith("quantile_net.quantile_net.") for k in state):
        family, layers = "qrdqn", _sequential(state, "quantile_net.quantile_net", source)
    elif "action_net.weight" in state:
        family = "actor_critic"
        layers = (
            _sequential(state, "mlp_extractor.shared_net", source)  # SB3 < 1.8
            + _sequential(state, "mlp_extractor.policy_net", source)
            + _linear(state, "action_net", source)
        )
    elif any(k.startswith("actor.latent_pi.") for k in state) or "actor.mu.weight" in state:
        family = "sac"  # latent_pi (Linear, act)*, then mu: Linear (gSDE: Linear, Hardtanh)
        if "actor.mu.0.weight" in state:
            raise GailjaxError(
                f"{source}: SAC with gSDE (use_sde=True; its mu is Linear + Hardtanh) is not "
                "supported; gailjax reads SAC models trained without it"
            )
        layers = _sequential(state, "actor.latent_pi", source) + _linear(state, "actor.mu", source)
    elif any(k.startswith("actor.mu.") for k in state):
        family = "td3"  # TD3 and DDPG: mu is (Linear, act)*, Linear, Tanh
        layers = _sequential(state, "actor.mu", source)
    else:
        names = ", ".join(sorted(state)[:6]) or "none"
        raise GailjaxError(
            f"{source}: not a supported SB3 policy (a DQN, QR-DQN, PPO, A2C, SAC, TD3 or DDPG "
            f"MlpPolicy): its weights are named {names}"
        )
    return family, _checked(layers, source, _FAMILY_NAMES[family])


def _checked(layers: list, source: str, what: str) -> list[tuple[np.ndarray, np.ndarray]]:
    """Linear layers that chain, with finite weights, as float32."""
    if not layers:
        raise GailjaxError(f"{source}: the {what} network has no layers")
    width = None
    for i, (weight, bias) in enumerate(layers):
        if weight.ndim != 2 or bias.shape != (weight.shape[0],):
            raise GailjaxError(
                f"{source}: layer {i} has weight {weight.shape} and bias {bias.shape}; "
                "expected a Linear layer (a CNN or another architecture is not supported)"
            )
        if width is not None and weight.shape[1] != width:
            raise GailjaxError(
                f"{source}: layer {i} takes {weight.shape[1]} inputs but the layer before "
                f"gives {width}"
            )
        if not (np.all(np.isfinite(weight)) and np.all(np.isfinite(bias))):
            raise GailjaxError(f"{source}: layer {i} has NaN or inf weights")
        width = weight.shape[0]
    # actor-critic: every policy_net layer is followed by the activation, action_net is not;
    # DQN and the critics: every layer but the last; SAC: latent_pi's all, mu not; TD3: all but
    # the last, then tanh. All are "activation between layers": one rule for all.
    return [(w.astype(np.float32), b.astype(np.float32)) for w, b in layers]


# --- VecNormalize --------------------------------------------------------------------------------


def _with_vecnormalize(network: SB3Network, path: Path) -> SB3Network:
    source = str(path)
    if not path.is_file():
        raise GailjaxFileNotFoundError(f"--vecnormalize: no such file {path}")
    data = safe_pickle.read_file(
        path, safe_pickle.MAX_PICKLE_BYTES, source, "a VecNormalize file (MAX_PICKLE_BYTES)"
    )
    record = read_vecnormalize(data, source)
    if not record.get("norm_obs", True):
        return network
    obs_rms = record.get("obs_rms")
    if not isinstance(obs_rms, Inert):
        raise GailjaxError(
            f"{source}: no observation statistics (obs_rms) of one Box observation "
            "(Dict observations are not supported)"
        )
    try:
        mean = np.asarray(obs_rms.get("mean"), np.float64)
        var = np.asarray(obs_rms.get("var"), np.float64)
        epsilon = float(record.get("epsilon", 1e-8))
        clip = record.get("clip_obs")
        clip = None if clip is None else float(clip)
    except (TypeError, ValueError, OverflowError) as err:  # OverflowError: an int of 400 digits
        raise GailjaxError(f"{source}: malformed VecNormalize statistics ({err})") from err
    if mean.shape != (network.obs_dim,):
        raise GailjaxError(
            f"{source}: obs_rms.mean has shape {mean.shape} for a network of "
            f"{network.obs_dim} inputs; is it the VecNormalize file of this model?"
        )
    if var.shape != mean.shape:
        raise GailjaxError(
            f"{source}: obs_rms.var has shape {var.shape} but obs_rms.mean (and the network) "
            f"{mean.shape}: a damaged VecNormalize file"
        )
    std = np.sqrt(var + epsilon)
    if not (np.all(np.isfinite(mean)) and np.all(np.isfinite(std)) and np.all(std > 0)):
        raise GailjaxError(f"{source}: non-finite or zero observation statistics")
    return dataclasses.replace(
        network,
        obs_mean=mean.astype(np.float32),
        obs_std=std.astype(np.float32),
        clip_obs=clip,
    )
