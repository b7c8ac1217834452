"""The result type every extraction algorithm returns."""

from __future__ import annotations

import dataclasses
from typing import Any

from sklearn.tree import DecisionTreeClassifier

from gailjax.metrics import ReturnStats
from gailjax.policies import Policy
from gailjax.rollout import Dataset
from gailjax.trees import TreeArrays, as_policy


@dataclasses.dataclass(frozen=True)
class Candidate:
    """One tree an algorithm produced on the way (an epoch, an iteration), with its score."""

    label: str
    tree: DecisionTreeClassifier
    arrays: TreeArrays
    reward: ReturnStats | None = None  # the algorithm's own evaluation, if it made one


@dataclasses.dataclass(frozen=True)
class Extraction:
    """An extracted tree: the selected one, how it was chosen, and what it was fitted on.

    ``tree`` is a plain scikit-learn estimator (usable without gailjax); ``arrays`` is its
    compiled form for batched JAX rollouts and fidelity.
    """

    algorithm: str
    env_name: str
    tree: DecisionTreeClassifier
    arrays: TreeArrays
    candidates: tuple[Candidate, ...]
    n_expert_pairs: int  # size of the expert data set at the end (the paper's column G)
    config: dict[str, Any]
    history: tuple[dict[str, Any], ...] = ()  # per-epoch/iteration diagnostics, if any
    expert_data: Dataset | None = None  # the final expert data set (state, expert action)

    @property
    def policy(self) -> Policy:
        return as_policy(self.arrays, name=f"{self.algorithm} tree")
