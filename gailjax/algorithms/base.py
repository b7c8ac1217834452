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
    # returns of the expert episodes the algorithm started from (the paper's columns H, I)
    expert_data_returns: tuple[float, ...] = ()

    @property
    def selected(self) -> Candidate:
        """The candidate that was returned."""
        return next(c for c in self.candidates if c.label == self.config["selected"])

    @property
    def policy(self) -> Policy:
        return as_policy(self.arrays, name=f"{self.algorithm} tree")


def best_candidate(candidates) -> int:
    """Index of the candidate with the highest mean evaluation return (the earliest on ties):
    Follow-The-Leader over every tree an algorithm produced."""
    return max(range(len(candidates)), key=lambda i: (candidates[i].reward.mean, -i))


def extraction_from_candidates(
    algorithm: str,
    env_name: str,
    candidates,
    *,
    config: dict[str, Any],
    expert_data: Dataset,
    history=(),
    best: int | None = None,
    expert_data_returns=(),
) -> Extraction:
    """The :class:`Extraction` that returns candidate ``best`` (default: the best by reward)."""
    candidates = tuple(candidates)
    best = best_candidate(candidates) if best is None else best
    chosen = candidates[best]
    return Extraction(
        algorithm=algorithm,
        env_name=env_name,
        tree=chosen.tree,
        arrays=chosen.arrays,
        candidates=candidates,
        n_expert_pairs=len(expert_data),
        config={**config, "selected": chosen.label},
        history=tuple(history),
        expert_data=expert_data,
        expert_data_returns=tuple(float(r) for r in expert_data_returns),
    )
