"""Experts: JAX DQN (discrete) and TD3 (continuous) trainers, the shipped zoo of trained
experts, and Stable-Baselines3 models read without PyTorch."""

from gailjax.experts.dqn import DQNConfig, DQNResult, QNetwork, train
from gailjax.experts.sb3 import expert_from_sb3
from gailjax.experts.td3 import TD3Config, TD3Result
from gailjax.experts.zoo import (
    TD3_ZOO_CONFIGS,
    ZOO_CONFIGS,
    load,
    save,
    train_and_save,
    zoo_expert,
)

__all__ = [
    "TD3_ZOO_CONFIGS",
    "TD3Config",
    "TD3Result",
    "ZOO_CONFIGS",
    "DQNConfig",
    "DQNResult",
    "QNetwork",
    "expert_from_sb3",
    "load",
    "save",
    "train",
    "train_and_save",
    "zoo_expert",
]
