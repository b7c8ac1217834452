"""Train the LunarLander-v3 expert: an SB3 PPO MlpPolicy with the RL Zoo's hyperparameters.

gailjax itself never needs PyTorch; this script does. Run it from the repository root in a venv
with SB3 and Box2D:

    python3 -m venv /tmp/sb3venv
    /tmp/sb3venv/bin/pip install torch==2.13.0 stable-baselines3 "gymnasium[box2d]"
    /tmp/sb3venv/bin/python benchmarks/train_lunarlander_sb3.py --minutes 50

It trains up to the Zoo's 1e6 steps (or until ``--minutes`` of wall time have passed), scores
the policy every 8 rollouts on 20 episodes and keeps the best, then scores the kept one on 100
gymnasium episodes (``predict(deterministic=True)``, resets seeded 1000 .. 1099, seeds no
checkpoint was scored on) and writes ``gailjax/experts/zoo/LunarLander-v3.zip`` (``model.save``
without the optimizer state) and ``LunarLander-v3.sb3.json`` beside it with the
hyperparameters, the steps trained, the score and the library versions. gailjax reads the zip
with ``gj.expert_from_sb3`` (no PyTorch).
"""

from __future__ import annotations

import argparse
import json
import time
import zipfile
from pathlib import Path

import gymnasium as gym
import numpy as np
import stable_baselines3 as sb3
import torch as th
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env

ENV = "LunarLander-v3"
OUT = Path(__file__).resolve().parents[1] / "gailjax" / "experts" / "zoo"
# rl-baselines3-zoo, hyperparams/ppo.yml, LunarLander
ZOO = dict(
    n_envs=16,
    n_timesteps=1_000_000,
    n_steps=1024,
    batch_size=64,
    gae_lambda=0.98,
    gamma=0.999,
    n_epochs=4,
    ent_coef=0.01,
)
SEED = 0


def score(model, episodes: int, first_seed: int) -> np.ndarray:
    """Undiscounted returns of ``predict(deterministic=True)`` from seeded resets."""
    env = gym.make(ENV)
    returns = []
    for episode in range(episodes):
        obs, _ = env.reset(seed=first_seed + episode)
        total, done = 0.0, False
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, reward, terminated, truncated, _ = env.step(int(action))
            total += float(reward)
            done = terminated or truncated
        returns.append(total)
    return np.asarray(returns)


class KeepBest(BaseCallback):
    """Every ``every`` rollouts: score on 20 episodes, save the best; stop at the deadline."""

    def __init__(self, path: Path, deadline: float, every: int = 8):
        super().__init__()
        self.path, self.deadline, self.every = path, deadline, every
        self.rollouts, self.best, self.best_steps = 0, -np.inf, 0

    def _on_step(self) -> bool:
        return time.time() < self.deadline  # False ends learn()

    def _on_rollout_end(self) -> None:
        self.rollouts += 1
        if self.rollouts % self.every == 0:
            mean = float(score(self.model, 20, first_seed=100_000 + self.rollouts * 20).mean())
            print(f"{self.num_timesteps} steps: {mean:.1f} over 20 episodes", flush=True)
            if mean > self.best:
                self.best, self.best_steps = mean, self.num_timesteps
                self.model.save(self.path)

    def _on_training_end(self) -> None:
        mean = float(score(self.model, 20, first_seed=200_000).mean())
        print(f"{self.num_timesteps} steps (end): {mean:.1f} over 20 episodes", flush=True)
        if mean > self.best:
            self.best, self.best_steps = mean, self.num_timesteps
            self.model.save(self.path)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--minutes", type=float, default=50.0)
    parser.add_argument("--episodes", type=int, default=100, help="of the final score")
    args = parser.parse_args()
    th.manual_seed(SEED)
    th.set_num_threads(1)
    started = time.time()
    path = OUT / f"{ENV}.zip"
    venv = make_vec_env(ENV, n_envs=ZOO["n_envs"], seed=SEED)
    hyper = {k: v for k, v in ZOO.items() if k not in ("n_envs", "n_timesteps")}
    model = PPO("MlpPolicy", venv, seed=SEED, verbose=0, **hyper)
    keep = KeepBest(path, deadline=started + 60 * args.minutes)
    model.learn(ZOO["n_timesteps"], callback=keep)
    best = PPO.load(path, device="cpu")
    # drop the optimizer state (gailjax never reads it; half the size)
    with zipfile.ZipFile(path) as zin:
        members = {n: zin.read(n) for n in zin.namelist() if not n.endswith("optimizer.pth")}
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zout:
        for name, data in members.items():
            zout.writestr(name, data)
    returns = score(best, args.episodes, first_seed=1000)
    record = {
        "format": "gailjax-sb3-expert/1",
        "env": ENV,
        "file": path.name,
        "algorithm": "PPO",
        "policy": "MlpPolicy (net_arch [64, 64], tanh)",
        "training": {
            "hyperparameters": "rl-baselines3-zoo hyperparams/ppo.yml, LunarLander",
            "config": ZOO,
            "seed": SEED,
            "steps_trained": int(model.num_timesteps),
            "kept_at_steps": int(keep.best_steps),
            "wall_minutes": round((time.time() - started) / 60, 1),
        },
        "score": {
            "episodes": len(returns),
            "reset_seeds": f"1000 .. {999 + len(returns)}",
            "policy": "predict(deterministic=True)",
            "mean": round(float(returns.mean()), 2),
            "std": round(float(returns.std()), 2),
            "min": round(float(returns.min()), 2),
            "fraction_at_least_200": round(float((returns >= 200).mean()), 2),
        },
        "versions": {
            "stable_baselines3": sb3.__version__,
            "torch": th.__version__,
            "gymnasium": gym.__version__,
            "numpy": np.__version__,
        },
    }
    (OUT / f"{ENV}.sb3.json").write_text(json.dumps(record, indent=2) + "\n")
    print(json.dumps(record["score"]), flush=True)


if __name__ == "__main__":
    main()
