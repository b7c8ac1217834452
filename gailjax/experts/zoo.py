"""The expert zoo: one trained expert per environment, shipped inside the package: a double
DQN for each discrete environment, a TD3 actor-critic (:mod:`gailjax.experts.td3`) for each
continuous one.

Each expert is two files: ``<env>.msgpack`` (the network's parameters, flax serialization) and
``<env>.json`` (environment, network, training seed and config, and the return measured over
100 episodes). ``gailjax train-expert --env E --seed S --out FILE`` writes the same pair, so
any zoo expert can be reproduced and any user-trained one loaded the same way.
"""

from __future__ import annotations

import json
from pathlib import Path

import flax.serialization
import jax
import jax.numpy as jnp
import numpy as np

from gailjax import envs as envs_lib
from gailjax.envs import EnvSpec
from gailjax.errors import GailjaxError, GailjaxFileNotFoundError
from gailjax.experts import td3
from gailjax.experts.dqn import DQNConfig, DQNResult, QNetwork, network_expert, train
from gailjax.files import read_json, write_atomic
from gailjax.metrics import episode_returns
from gailjax.policies import Expert, check_expert_for_env, controller
from gailjax.provenance import versions

ZOO_DIR = Path(__file__).resolve().parent / "zoo"
FORMAT = "gailjax-dqn-expert/1"
TD3_FORMAT = "gailjax-td3-expert/1"
EVAL_EPISODES = 100
EVAL_SEED = 2024  # the evaluation recorded in the metadata; tests re-evaluate on other seeds
PRECISE_EVAL_EPISODES = 1000  # recorded too: Acrobot and MountainCar returns are noisy

# The configurations and seeds the shipped experts were trained with.
ZOO_CONFIGS: dict[str, tuple[DQNConfig, int]] = {
    "CartPole-v1": (
        DQNConfig(
            total_steps=400_000,
            updates_per_step=2,
            buffer_size=100_000,
            learning_rate=2.5e-4,
            target_update_interval=250,
            hidden=(128, 128),
            eps_decay_fraction=0.1,
            n_evals=40,
            eval_episodes=32,
        ),
        0,
    ),
    "MountainCar-v0": (
        DQNConfig(
            total_steps=300_000,
            updates_per_step=4,
            buffer_size=50_000,
            learning_rate=1e-3,
            target_update_interval=500,
            obs_offset=(-0.3, 0.0),
            obs_scale=(0.9, 0.07),
            n_evals=25,
            max_explore_repeat=30,
            learning_starts=2000,
        ),
        0,
    ),
    "Acrobot-v1": (
        DQNConfig(
            total_steps=400_000,
            updates_per_step=4,
            buffer_size=100_000,
            learning_rate=5e-4,
            target_update_interval=500,
            obs_scale=(1.0, 1.0, 1.0, 1.0, 3.0, 6.0),
            n_evals=40,
            eval_episodes=128,
            max_explore_repeat=10,
            learning_starts=2000,
        ),
        # of seeds 0 and 1, the better over 1000 validation episodes (-77.1 vs -78.5)
        1,
    ),
}


# The continuous environments' TD3 experts: configurations and seeds.
TD3_ZOO_CONFIGS: dict[str, tuple[td3.TD3Config, int]] = {
    "Pendulum-v1": (td3.TD3Config(total_steps=20_000, n_evals=10), 0),
    "MountainCarContinuous-v0": (
        td3.TD3Config(
            total_steps=60_000,
            n_envs=8,
            n_evals=10,
            learning_starts=10_000,
            noise_correlation=0.98,
            exploration_noise=0.5,
        ),
        0,
    ),
}


# experts trained outside gailjax and shipped as Stable-Baselines3 zips, read by the SB3 reader
# (no PyTorch): env -> the zip in ZOO_DIR; its record (how it was trained, its score in
# gymnasium) is ``<env>.sb3.json`` beside it (``benchmarks/train_lunarlander_sb3.py``)
SB3_ZOO: dict[str, str] = {"LunarLander-v3": "LunarLander-v3.zip"}


def zoo_config(env_name: str) -> tuple[DQNConfig | td3.TD3Config, int]:
    if env_name in TD3_ZOO_CONFIGS:
        return TD3_ZOO_CONFIGS[env_name]
    if env_name in SB3_ZOO:
        raise GailjaxError(
            f"env: {env_name}'s zoo expert is an SB3 zip ({SB3_ZOO[env_name]}, made by "
            "benchmarks/train_lunarlander_sb3.py), not trained by gailjax: no training config"
        )
    if env_name not in ZOO_CONFIGS:
        known = ", ".join([*ZOO_CONFIGS, *TD3_ZOO_CONFIGS, *SB3_ZOO])
        raise GailjaxError(f"env: no zoo expert for {env_name!r}; the zoo has {known}")
    return ZOO_CONFIGS[env_name]


def zoo_path(env_name: str) -> Path:
    zoo_config(env_name)
    return ZOO_DIR / f"{env_name}.msgpack"


def zoo_expert(env_name: str) -> Expert:
    """The shipped expert for ``env_name``: gailjax's own DQN or TD3, or (LunarLander-v3) an
    SB3 PPO zip read without PyTorch (:data:`SB3_ZOO`)."""
    if env_name in SB3_ZOO:
        from gailjax.experts.sb3 import expert_from_sb3

        return expert_from_sb3(ZOO_DIR / SB3_ZOO[env_name], name=f"SB3 PPO expert {env_name}")
    return load(zoo_path(env_name))


def sb3_record(env_name: str) -> dict:
    """The record of a shipped SB3 expert: training settings and its score in gymnasium."""
    return read_json(ZOO_DIR / f"{env_name}.sb3.json", "expert")


def metadata_path(path: str | Path) -> Path:
    return Path(path).with_suffix(".json")


def save(
    path: str | Path,
    env: EnvSpec,
    result: DQNResult | td3.TD3Result,
    config: DQNConfig | td3.TD3Config,
    seed: int,
) -> dict:
    """Evaluate ``result``'s expert over 100 episodes and write ``path`` + its metadata JSON."""
    path = Path(path)
    if path.suffix != ".msgpack":
        raise GailjaxError(f"out: expert files end in .msgpack, got {path.name!r}")
    stats = episode_returns(env, result.expert, EVAL_SEED, EVAL_EPISODES)
    precise = episode_returns(env, result.expert, EVAL_SEED + 1, PRECISE_EVAL_EPISODES)
    if isinstance(result, td3.TD3Result):
        actor = result.actor
        fmt, algorithm = TD3_FORMAT, "TD3"
        network = {
            "type": "TD3 actor + twin critic",
            "action_low": list(actor.action_low),
            "action_high": list(actor.action_high),
            "hidden": list(actor.hidden),
            "obs_offset": None if actor.obs_offset is None else list(actor.obs_offset),
            "obs_scale": None if actor.obs_scale is None else list(actor.obs_scale),
        }
    else:
        module = result.module
        fmt, algorithm = FORMAT, "double DQN"
        network = {
            "type": "QNetwork",
            "n_actions": module.n_actions,
            "hidden": list(module.hidden),
            "obs_offset": None if module.obs_offset is None else list(module.obs_offset),
            "obs_scale": None if module.obs_scale is None else list(module.obs_scale),
        }
    meta = {
        "format": fmt,
        "env": env.name,
        "network": network,
        "training": {
            "algorithm": algorithm,
            "seed": seed,
            "config": config.to_dict(),
            "seconds": result.seconds,
            "eval_env_steps": result.eval_env_steps.tolist(),
            "eval_returns": result.eval_returns.tolist(),
        },
        "evaluation": {"seed": EVAL_SEED, **stats.to_dict()},
        "evaluation_precise": {"seed": EVAL_SEED + 1, **precise.to_dict()},
        "versions": versions(),
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(path, flax.serialization.to_bytes(result.params))
    write_atomic(metadata_path(path), (json.dumps(meta, indent=2) + "\n").encode())
    return meta


def read_metadata(path: str | Path) -> dict:
    meta_file = metadata_path(path)
    if not meta_file.exists():
        raise GailjaxFileNotFoundError(
            f"expert: {meta_file} is missing; an expert is a .msgpack file with its .json "
            "metadata beside it (as written by `gailjax train-expert`)"
        )
    meta = read_json(meta_file, "expert")
    if not isinstance(meta, dict) or meta.get("format") not in (FORMAT, TD3_FORMAT):
        raise GailjaxError(
            f"expert: {meta_file} is not a gailjax expert (format {FORMAT!r} or {TD3_FORMAT!r})"
        )
    _check_metadata(meta, meta_file)
    return meta


def _check_metadata(meta: dict, meta_file: Path) -> None:
    """The fields :func:`load` builds the network from, each of the kind :func:`save` writes:
    damage is one line naming the file and the field, not a traceback from flax."""

    def bad(field: str, want: str, value):
        shown = repr(value)
        shown = shown if len(shown) <= 60 else shown[:60] + "..."
        return GailjaxError(f"expert: {meta_file}: {field} must be {want}, got {shown}")

    def is_int(x) -> bool:
        return isinstance(x, int) and not isinstance(x, bool)

    def numbers(x) -> bool:
        return isinstance(x, list) and all(
            isinstance(v, (int, float)) and not isinstance(v, bool) for v in x
        )

    if not isinstance(meta.get("env"), str):
        raise bad("'env'", "an environment name", meta.get("env"))
    training = meta.get("training")
    seed = training.get("seed") if isinstance(training, dict) else training
    if not is_int(seed):
        raise bad("training.seed", "the training seed (an integer)", seed)
    if "network" not in meta:
        raise GailjaxError(f"expert: {meta_file} has no 'network' (the network's sizes)")
    net = meta["network"]
    if not isinstance(net, dict):
        raise bad("'network'", "an object of the network's sizes", net)
    hidden = net.get("hidden")
    if not (isinstance(hidden, list) and hidden and all(is_int(h) and h > 0 for h in hidden)):
        raise bad("network.hidden", "a list of positive layer widths", hidden)
    if meta["format"] == TD3_FORMAT:
        fields = ("action_low", "action_high", "obs_offset", "obs_scale")
    else:
        fields = ("obs_offset", "obs_scale")
        if not (is_int(net.get("n_actions")) and net["n_actions"] > 0):
            raise bad("network.n_actions", "a positive integer", net.get("n_actions"))
    for field in fields:
        value = net.get(field, "(missing)")
        optional = field.startswith("obs_")
        if not (numbers(value) or (optional and value is None)):
            want = "a list of numbers" + (" or null" if optional else "")
            raise bad(f"network.{field}", want, value)


def load(path: str | Path) -> Expert:
    """Load an expert written by :func:`save` (or ``gailjax train-expert``)."""
    path = Path(path)
    if not path.exists():
        raise GailjaxFileNotFoundError(f"expert: no such file {path}")
    meta = read_metadata(path)
    env = envs_lib.make(meta["env"])
    net = meta["network"]
    if meta["format"] == TD3_FORMAT:
        return _load_td3(path, meta, env)
    module = QNetwork(
        n_actions=int(net["n_actions"]),
        hidden=tuple(net["hidden"]),
        obs_offset=None if net["obs_offset"] is None else tuple(net["obs_offset"]),
        obs_scale=None if net["obs_scale"] is None else tuple(net["obs_scale"]),
    )
    params = _restore(path, lambda: module.init(jax.random.key(0), jnp.zeros(env.obs_dim)))
    name = f"DQN expert {meta['env']} (seed {meta['training']['seed']})"
    # the network is ours and _restore checked its parameters: no probe (start-up time)
    return network_expert(module, params, env, name=name, check=False)


def _load_td3(path: Path, meta: dict, env: EnvSpec):
    net = meta["network"]
    if (tuple(net["action_low"]), tuple(net["action_high"])) != (env.action_low, env.action_high):
        raise GailjaxError(f"expert: {path}'s action bounds do not match {env.name}'s")
    actor, critic = td3.make_networks(env, net)
    obs0 = jnp.zeros(env.obs_dim, jnp.float32)
    params = _restore(
        path,
        lambda: {
            "actor": actor.init(jax.random.key(0), obs0),
            "critic": critic.init(
                jax.random.key(0), obs0, jnp.zeros(env.action_dim), method=td3.TwinCritic.both
            ),
        },
    )
    name = f"TD3 expert {meta['env']} (seed {meta['training']['seed']})"
    return td3.network_expert(actor, critic, params, env, name=name, check=False)


def _restore(path: Path, init):
    """The parameters in ``path``, checked against the network ``init`` would make. Only the
    shapes of ``init`` are traced (``jax.eval_shape``): running it would compile a dozen
    small programs, seconds of every command's start-up."""
    template = jax.eval_shape(init)
    try:
        params = flax.serialization.from_bytes(template, path.read_bytes())
    except (ValueError, KeyError) as err:
        raise GailjaxError(f"expert: {path} does not match its metadata's network: {err}") from err
    expected = jax.tree.leaves_with_path(template)
    got = jax.tree.leaves(params)
    for (where, want), have in zip(expected, got, strict=True):
        if tuple(np.shape(have)) != tuple(want.shape):
            raise GailjaxError(
                f"expert: {path} does not match its metadata's network: "
                f"{jax.tree_util.keystr(where)} has shape {np.shape(have)}, expected {want.shape}"
            )
    if not all(np.isfinite(leaf).all() for leaf in got):
        raise GailjaxError(f"expert: {path} holds non-finite parameters (NaN or inf)")
    return jax.tree.map(lambda x, t: np.asarray(x, t.dtype), params, template)


SB3_PREFIX = "sb3:"


def resolve_expert(source: str, env: str | EnvSpec, vecnormalize: str | Path | None = None):
    """``"zoo"`` (the shipped DQN or TD3 expert), ``"controller"`` (closed-form), a ``.msgpack``
    path, or ``"sb3:PATH.zip"`` (a Stable-Baselines3 model, with its ``vecnormalize``
    statistics if the model was trained under VecNormalize)."""
    env = envs_lib.make(env)
    if source.startswith(SB3_PREFIX):
        from gailjax.experts.sb3 import expert_from_sb3

        path = source[len(SB3_PREFIX) :]
        if not path:
            raise GailjaxError("expert: 'sb3:' needs a path, e.g. sb3:my_model.zip")
        return expert_from_sb3(path, vecnormalize=vecnormalize, env=env)
    if vecnormalize is not None:
        raise GailjaxError(
            f"--vecnormalize: only an SB3 expert (--expert sb3:PATH.zip) takes VecNormalize "
            f"statistics, not {source!r}"
        )
    name = envs_lib.bare_id(env.name)  # gymnasium:CartPole-v1 has CartPole-v1's experts
    if source == "zoo":
        return zoo_expert(name)
    if source == "controller":
        return controller(name)
    path = Path(source)
    if path.suffix != ".msgpack":
        raise GailjaxError(
            f"expert: expected 'zoo', 'controller' or a .msgpack file written by "
            f"`gailjax train-expert` (or sb3:PATH.zip, a Stable-Baselines3 model), got {source!r}"
        )
    meta = read_metadata(path) if path.exists() else None
    if meta is not None and envs_lib.bare_id(meta["env"]) != name:
        raise GailjaxError(f"expert: {path} was trained on {meta['env']}, not {env.name}")
    expert = load(path)
    check_expert_for_env(expert, env)
    return expert


# each action space's off-policy trainer: double DQN for discrete actions, TD3 for a box
_TRAINERS = {"discrete": train, "box": td3.train}


def train_and_save(
    env_name: str,
    path: str | Path,
    seed: int | None = None,
    *,
    progress: bool = False,
    **overrides,
) -> dict:
    """Train ``env_name``'s zoo configuration (optionally another seed or settings) and save."""
    env = envs_lib.make(env_name)
    config, zoo_seed = zoo_config(env.name)
    if overrides:
        config = type(config)(**{**config.to_dict(), **overrides})
    seed = zoo_seed if seed is None else seed
    trainer = _TRAINERS[env.action_space.kind]
    result = trainer(env, config, seed, progress=progress)
    return save(path, env, result, config, seed)
