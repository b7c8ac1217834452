"""Make the Stable-Baselines3 fixtures of tests/test_sb3.py (run with a venv that has PyTorch).

gailjax never needs PyTorch; only this script does. Run it from the repository root with

    python3 -m venv /tmp/sb3venv
    /tmp/sb3venv/bin/pip install torch==2.13.0 stable-baselines3 sb3-contrib gymnasium
    /tmp/sb3venv/bin/python tests/data/make_sb3_fixtures.py

It trains small models for a few thousand steps (a minute or two on a CPU), saves each as SB3
does (``model.save``), and writes beside each ``NAME.zip`` a ``NAME.npz`` with fixed states and
what PyTorch computed on them: the network's raw action values (Q-values, action logits or the
mean of QR-DQN's quantiles) and ``model.predict(..., deterministic=True)``. The optimizer state
(``policy.optimizer.pth``) is dropped from the zips to keep them small; gailjax never reads it.
"""

from __future__ import annotations

import io
import json
import zipfile
from pathlib import Path

import gymnasium as gym
import numpy as np
import sb3_contrib
import stable_baselines3 as sb3
import torch as th
from sb3_contrib import QRDQN
from stable_baselines3 import A2C, DQN, PPO
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

OUT = Path(__file__).resolve().parent / "sb3"
N_VISITED, N_RANDOM = 48, 16


class TinyImages(gym.Env):
    """8x8 one-channel images: only for a small CnnPolicy file that gailjax must refuse."""

    observation_space = gym.spaces.Box(0, 255, (1, 8, 8), np.uint8)
    action_space = gym.spaces.Discrete(2)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return self.observation_space.sample(), {}

    def step(self, action):
        return self.observation_space.sample(), 0.0, True, False, {}


class TinyCNN(BaseFeaturesExtractor):
    def __init__(self, observation_space, features_dim=4):
        super().__init__(observation_space, features_dim)
        self.cnn = th.nn.Sequential(th.nn.Conv2d(1, 2, 3), th.nn.Flatten())
        self.linear = th.nn.Linear(2 * 6 * 6, features_dim)

    def forward(self, obs):
        return self.linear(self.cnn(obs))


def _strip_optimizer(path: Path) -> None:
    """Rewrite the zip without ``policy.optimizer.pth`` (Adam's moments: half the size)."""
    with zipfile.ZipFile(path) as zin:
        members = {n: zin.read(n) for n in zin.namelist() if n != "policy.optimizer.pth"}
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zout:
        for name, data in members.items():
            zout.writestr(name, data)


def _states(model, env_id: str, vecnorm: VecNormalize | None, seed: int) -> np.ndarray:
    """Raw observations: states the model visits (deterministic, from seeded resets), plus
    random ones inside a box a little wider than the visited range."""
    env = gym.make(env_id)
    visited = []
    for episode in range(4):
        obs, _ = env.reset(seed=seed + episode)
        for _ in range(N_VISITED // 4 * 5):
            visited.append(obs)
            policy_obs = obs if vecnorm is None else vecnorm.normalize_obs(obs)
            action, _ = model.predict(policy_obs, deterministic=True)
            obs, _, terminated, truncated, _ = env.step(int(action))
            if terminated or truncated:
                break
    visited = np.asarray(visited, np.float32)
    rng = np.random.default_rng(seed)
    pick = rng.choice(len(visited), size=min(N_VISITED, len(visited)), replace=False)
    visited = visited[np.sort(pick)]
    low, high = visited.min(axis=0), visited.max(axis=0)
    span = high - low + 1e-3
    random = rng.uniform(low - 0.25 * span, high + 0.25 * span, size=(N_RANDOM, len(low)))
    return np.concatenate([visited, random.astype(np.float32)])


def _values(model, obs: np.ndarray) -> np.ndarray:
    """The network's raw action values on (normalised) observations, computed by PyTorch."""
    policy = model.policy
    with th.no_grad():
        x = th.as_tensor(obs, dtype=th.float32)
        if isinstance(model, QRDQN):
            return policy.quantile_net(x).mean(dim=1).numpy()
        if isinstance(model, DQN):
            return policy.q_net(x).numpy()
        features = policy.extract_features(x)
        latent_pi = policy.mlp_extractor.forward_actor(
            features if policy.share_features_extractor else features[0]
        )
        return policy.action_net(latent_pi).numpy()


def _save(name: str, model, env_id: str, vecnorm: VecNormalize | None = None) -> None:
    path = OUT / f"{name}.zip"
    model.save(path)
    _strip_optimizer(path)
    raw = _states(model, env_id, vecnorm, seed=len(name))
    obs = raw if vecnorm is None else vecnorm.normalize_obs(raw).astype(np.float32)
    values = _values(model, obs)
    actions = np.array([int(model.predict(o, deterministic=True)[0]) for o in obs])
    assert np.array_equal(actions, values.argmax(axis=1)), name
    if vecnorm is not None:
        vecnorm.save(OUT / f"{name}.vecnormalize.pkl")
    np.savez(
        OUT / f"{name}.npz",
        states=raw,
        values=values.astype(np.float32),
        actions=actions.astype(np.int64),
    )
    print(f"{name}: {path.stat().st_size / 1024:.0f} KiB, actions {np.bincount(actions)}")


def main() -> None:
    OUT.mkdir(exist_ok=True)
    th.manual_seed(0)
    th.set_num_threads(1)

    model = DQN(
        "MlpPolicy",
        "CartPole-v1",
        policy_kwargs=dict(net_arch=[64, 64]),
        learning_starts=1000,
        exploration_fraction=0.2,
        target_update_interval=500,
        train_freq=4,
        learning_rate=1e-3,
        seed=0,
    )
    _save("dqn_cartpole", model.learn(20_000), "CartPole-v1")
    dqn_cartpole = model

    # a non-default activation: the data JSON holds it only as the class's repr (a string)
    model = DQN(
        "MlpPolicy",
        "Acrobot-v1",
        policy_kwargs=dict(net_arch=[32, 32], activation_fn=th.nn.Tanh),
        learning_starts=500,
        seed=1,
    )
    _save("dqn_acrobot_tanh", model.learn(4_000), "Acrobot-v1")

    model = PPO("MlpPolicy", "CartPole-v1", n_steps=512, batch_size=64, seed=2)
    _save("ppo_cartpole", model.learn(10_000), "CartPole-v1")

    model = A2C("MlpPolicy", "Acrobot-v1", seed=3)
    _save("a2c_acrobot", model.learn(4_000), "Acrobot-v1")

    venv = VecNormalize(DummyVecEnv([lambda: gym.make("MountainCar-v0")]), gamma=0.99)
    model = PPO(
        "MlpPolicy",
        venv,
        n_steps=256,
        batch_size=64,
        policy_kwargs=dict(net_arch=dict(pi=[32, 32], vf=[32]), activation_fn=th.nn.ReLU),
        seed=4,
    )
    model.learn(4_000)
    venv.training = False
    _save("ppo_mountaincar_vecnormalize", model, "MountainCar-v0", vecnorm=venv)

    model = QRDQN(
        "MlpPolicy",
        "CartPole-v1",
        policy_kwargs=dict(net_arch=[64, 64], n_quantiles=25),
        learning_starts=1000,
        target_update_interval=500,
        exploration_fraction=0.2,
        learning_rate=1e-3,
        train_freq=4,
        seed=5,
    )
    _save("qrdqn_cartpole", model.learn(10_000), "CartPole-v1")

    # what gailjax refuses, each saved untrained: continuous actions, Dict observations, a CNN
    path = OUT / "ppo_pendulum_continuous.zip"
    PPO("MlpPolicy", "Pendulum-v1", policy_kwargs=dict(net_arch=[8]), seed=6).save(path)
    _strip_optimizer(path)
    dict_env = gym.wrappers.TransformObservation(
        gym.make("CartPole-v1"),
        lambda obs: {"state": obs},
        gym.spaces.Dict({"state": gym.make("CartPole-v1").observation_space}),
    )
    path = OUT / "ppo_cartpole_dict_obs.zip"
    PPO("MultiInputPolicy", dict_env, policy_kwargs=dict(net_arch=[8]), seed=7).save(path)
    _strip_optimizer(path)

    path = OUT / "dqn_tiny_cnn.zip"
    policy_kwargs = dict(features_extractor_class=TinyCNN, net_arch=[8])
    DQN("CnnPolicy", TinyImages(), policy_kwargs=policy_kwargs, buffer_size=10, seed=8).save(path)
    _strip_optimizer(path)

    # PyTorch's legacy (pre-1.6, not zip) serialisation of the same DQN's policy.pth
    src, dst = OUT / "dqn_cartpole.zip", OUT / "dqn_cartpole_legacy_pth.zip"
    state = dqn_cartpole.policy.state_dict()
    buffer = io.BytesIO()
    th.save(state, buffer, _use_new_zipfile_serialization=False)
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as zout:
        for member in zin.namelist():
            data = buffer.getvalue() if member == "policy.pth" else zin.read(member)
            zout.writestr(member, data)

    versions = {
        "stable_baselines3": sb3.__version__,
        "sb3_contrib": sb3_contrib.__version__,
        "torch": th.__version__,
        "gymnasium": gym.__version__,
        "numpy": np.__version__,
    }
    (OUT / "VERSIONS.json").write_text(json.dumps(versions, indent=2) + "\n")


if __name__ == "__main__":
    main()
