"""Make the Stable-Baselines3 fixtures of tests/test_sb3.py (run with a venv that has PyTorch).

gailjax never needs PyTorch; only this script does. Run it from the repository root with

    python3 -m venv /tmp/sb3venv
    /tmp/sb3venv/bin/pip install torch==2.13.0 stable-baselines3 sb3-contrib gymnasium
    /tmp/sb3venv/bin/python tests/data/make_sb3_fixtures.py          # the discrete fixtures
    /tmp/sb3venv/bin/python tests/data/make_sb3_fixtures.py --box    # the Box-action ones

It trains small models for a few thousand steps (a minute or two on a CPU), saves each as SB3
does (``model.save``), and writes beside each ``NAME.zip`` a ``NAME.npz`` with fixed states and
what PyTorch computed on them: the network's raw action values (Q-values, action logits or the
mean of QR-DQN's quantiles) and ``model.predict(..., deterministic=True)``. The optimizer state
(``policy.optimizer.pth``) is dropped from the zips to keep them small; gailjax never reads it.

``--box`` makes only the fixtures of Box (continuous) actions, leaving the discrete ones as they
are: SAC, TD3, DDPG, PPO and A2C on Pendulum-v1 and a SAC on MountainCarContinuous-v0 with
VecNormalize, each trained a few hundred steps (parity, not skill, is the point). Their npz holds
``states``, ``actions`` (``predict(deterministic=True)``, float32 ``[N, action_dim]``), ``mean``
(the network's output before SB3 squashes or clips it) and, for SAC/TD3/DDPG, the critic:
``q_actions`` (random actions in the box, as the environment takes them), ``q_all`` (each
Q-network on ``(state, scale_action(action))``, ``[N, n_critics]``), ``q`` (what gailjax calls
"the" Q: the min over the twin critics for SAC, as SAC's actor loss takes it; ``qf0`` for
TD3/DDPG, ``critic.q1_forward`` as their actor loss takes it) and ``q_policy`` (the same Q at the
predicted actions). It also writes ``ppo_pendulum_continuous.npz`` for the untrained PPO zip
that the discrete run saved (the zip is read, not rewritten).

``--lunarlander`` writes ``ppo_lunarlander_zoo.npz``, states and PyTorch's logits and actions,
for the LunarLander-v3 expert that ``benchmarks/train_lunarlander_sb3.py`` trained (its zip in
gailjax/experts/zoo is read, not rewritten; needs gymnasium[box2d]).
"""

from __future__ import annotations

import io
import json
import sys
import zipfile
from pathlib import Path

import gymnasium as gym
import numpy as np
import sb3_contrib
import stable_baselines3 as sb3
import torch as th
from sb3_contrib import QRDQN
from stable_baselines3 import A2C, DDPG, DQN, PPO, SAC, TD3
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
    with zipfile.ZipFile(path) as zin:  # SAC and TD3 have actor. and critic.optimizer.pth
        members = {n: zin.read(n) for n in zin.namelist() if not n.endswith("optimizer.pth")}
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
            box = isinstance(env.action_space, gym.spaces.Box)
            obs, _, terminated, truncated, _ = env.step(action if box else int(action))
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


# --- Box (continuous) actions --------------------------------------------------------------------


def _box_outputs(model, obs: np.ndarray) -> dict[str, np.ndarray]:
    """On (normalised) observations: the network's output before SB3 squashes or clips it, and
    for SAC/TD3/DDPG their critic, all computed by PyTorch."""
    policy = model.policy
    out = {}
    with th.no_grad():
        x = th.as_tensor(obs, dtype=th.float32)
        if isinstance(model, SAC):
            mean, _, _ = policy.actor.get_action_dist_params(x)
            out["mean"] = mean.numpy()  # predict: unscale_action(tanh(mean))
        elif isinstance(model, TD3):  # DDPG too: TD3's policy
            out["mean"] = policy.actor(x).numpy()  # mu ends in tanh; predict: unscale_action
        else:
            features = policy.extract_features(x)
            latent_pi = policy.mlp_extractor.forward_actor(
                features if policy.share_features_extractor else features[0]
            )
            out["mean"] = policy.action_net(latent_pi).numpy()  # predict: clip to the box
        if isinstance(model, (SAC, TD3)):
            space = model.action_space
            rng = np.random.default_rng(len(obs))
            q_actions = rng.uniform(space.low, space.high, (len(obs), space.shape[0]))
            q_actions = q_actions.astype(np.float32)
            predicted = model.predict(obs, deterministic=True)[0].astype(np.float32)

            def q_all(actions):
                scaled = th.as_tensor(policy.scale_action(actions), dtype=th.float32)
                return th.cat(policy.critic(x, scaled), dim=1).numpy()

            def q(actions):
                if isinstance(model, SAC):  # SAC's actor loss: min over the critics
                    return q_all(actions).min(axis=1)
                scaled = th.as_tensor(policy.scale_action(actions), dtype=th.float32)
                return policy.critic.q1_forward(x, scaled).numpy()[:, 0]  # TD3's actor loss

            out["q_actions"] = q_actions
            out["q_all"] = q_all(q_actions)
            out["q"] = q(q_actions)
            out["q_policy"] = q(predicted)
    return out


def _save_box(name: str, model, env_id: str, vecnorm: VecNormalize | None = None) -> None:
    path = OUT / f"{name}.zip"
    model.save(path)
    _strip_optimizer(path)
    _write_box_reference(name, model, env_id, vecnorm)
    if vecnorm is not None:
        vecnorm.save(OUT / f"{name}.vecnormalize.pkl")


def _write_box_reference(name, model, env_id, vecnorm=None) -> None:
    raw = _states(model, env_id, vecnorm, seed=len(name))
    obs = raw if vecnorm is None else vecnorm.normalize_obs(raw).astype(np.float32)
    outputs = _box_outputs(model, obs)
    actions = np.stack([model.predict(o, deterministic=True)[0] for o in obs])
    arrays = {k: np.asarray(v, np.float32) for k, v in outputs.items()}
    np.savez(OUT / f"{name}.npz", states=raw, actions=actions.astype(np.float32), **arrays)
    low, high = model.action_space.low, model.action_space.high
    at_bound = np.mean(np.isclose(actions, low) | np.isclose(actions, high))
    print(
        f"{name}: {(OUT / f'{name}.zip').stat().st_size / 1024:.0f} KiB, actions "
        f"{actions.min():.3f} .. {actions.max():.3f}, {at_bound:.0%} at a bound"
    )


def box_fixtures() -> None:
    th.manual_seed(0)
    th.set_num_threads(1)
    small = dict(learning_starts=100, batch_size=64, buffer_size=2_000)

    model = SAC("MlpPolicy", "Pendulum-v1", policy_kwargs=dict(net_arch=[32, 32]), seed=10, **small)
    _save_box("sac_pendulum", model.learn(600), "Pendulum-v1")

    model = TD3("MlpPolicy", "Pendulum-v1", policy_kwargs=dict(net_arch=[32, 32]), seed=11, **small)
    _save_box("td3_pendulum", model.learn(600), "Pendulum-v1")

    # DDPG: one critic (n_critics=1), a tanh activation from the data JSON's class repr
    kwargs = dict(net_arch=[16, 16], activation_fn=th.nn.Tanh)
    model = DDPG("MlpPolicy", "Pendulum-v1", policy_kwargs=kwargs, seed=12, **small)
    _save_box("ddpg_pendulum", model.learn(400), "Pendulum-v1")

    # PPO/A2C: the action_net's mean is clipped to the box by predict; a few hundred steps
    # leave it near 0, so its weights are scaled up to put some means outside [-2, 2]
    model = PPO(
        "MlpPolicy",
        "Pendulum-v1",
        n_steps=256,
        batch_size=64,
        policy_kwargs=dict(net_arch=dict(pi=[32, 32], vf=[16])),
        seed=13,
    ).learn(512)
    with th.no_grad():
        model.policy.action_net.weight.mul_(200.0)
    _save_box("ppo_pendulum", model, "Pendulum-v1")

    model = A2C("MlpPolicy", "Pendulum-v1", policy_kwargs=dict(net_arch=[16, 16]), seed=14)
    model.learn(500)
    with th.no_grad():
        model.policy.action_net.weight.mul_(100.0)
    _save_box("a2c_pendulum", model, "Pendulum-v1")

    # gSDE with squash_output: predict is unscale_action(tanh(mean)), not a clip
    model = PPO(
        "MlpPolicy",
        "Pendulum-v1",
        n_steps=256,
        batch_size=64,
        use_sde=True,
        policy_kwargs=dict(net_arch=[16], squash_output=True),
        seed=15,
    ).learn(256)
    with th.no_grad():
        model.policy.action_net.weight.mul_(20.0)
    _save_box("ppo_pendulum_sde_squash", model, "Pendulum-v1")

    venv = VecNormalize(DummyVecEnv([lambda: gym.make("MountainCarContinuous-v0")]), gamma=0.99)
    model = SAC("MlpPolicy", venv, policy_kwargs=dict(net_arch=[16, 16]), seed=16, **small)
    model.learn(400)
    venv.training = False
    _save_box("sac_mountaincarcontinuous_vecnormalize", model, "MountainCarContinuous-v0", venv)

    # the untrained PPO the discrete run saved as a refusal fixture: read, not rewritten
    model = PPO("MlpPolicy", "Pendulum-v1", policy_kwargs=dict(net_arch=[8]), seed=6)
    # its optimizer state was dropped: load the policy's weights only
    model.set_parameters(str(OUT / "ppo_pendulum_continuous.zip"), exact_match=False)
    _write_box_reference("ppo_pendulum_continuous", model, "Pendulum-v1")


def lunarlander_reference() -> None:
    path = OUT.parents[2] / "gailjax" / "experts" / "zoo" / "LunarLander-v3.zip"
    model = PPO("MlpPolicy", "LunarLander-v3", seed=0)
    model.set_parameters(str(path), exact_match=False)  # its optimizer state was dropped
    raw = _states(model, "LunarLander-v3", None, seed=7)
    values = _values(model, raw)
    actions = np.array([int(model.predict(o, deterministic=True)[0]) for o in raw])
    assert np.array_equal(actions, values.argmax(axis=1))
    np.savez(
        OUT / "ppo_lunarlander_zoo.npz",
        states=raw,
        values=values.astype(np.float32),
        actions=actions.astype(np.int64),
    )
    print(f"ppo_lunarlander_zoo: actions {np.bincount(actions)}")


if __name__ == "__main__":
    if sys.argv[1:] == ["--box"]:
        box_fixtures()
    elif sys.argv[1:] == ["--lunarlander"]:
        lunarlander_reference()
    elif sys.argv[1:]:
        sys.exit(f"usage: {sys.argv[0]} [--box | --lunarlander]")
    else:
        main()
