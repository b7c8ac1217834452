"""Experts: a JAX DQN trainer, the shipped zoo of trained experts, and Stable-Baselines3 models
read without PyTorch."""

from gailjax.experts.dqn import DQNConfig, DQNResult, QNetwork, train
from gailjax.experts.sb3 import expert_from_sb3
from gailjax.experts.zoo import ZOO_CONFIGS, load, save, train_and_save, zoo_expert

__all__ = [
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
