"""Experts: a JAX DQN trainer and the shipped zoo of trained experts."""

from gailjax.experts.dqn import DQNConfig, DQNResult, QNetwork, train
from gailjax.experts.zoo import ZOO_CONFIGS, load, save, train_and_save, zoo_expert

__all__ = [
    "ZOO_CONFIGS",
    "DQNConfig",
    "DQNResult",
    "QNetwork",
    "load",
    "save",
    "train",
    "train_and_save",
    "zoo_expert",
]
