"""gailjax: readable decision trees extracted from black-box RL policies, with batched JAX
rollouts and vectorised fidelity."""

from gailjax import (
    algorithms,
    envs,
    experts,
    metrics,
    policies,
    protocol,
    refinement,
    rollout,
    trees,
)
from gailjax.algorithms import Candidate, Extraction, GAILConfig, behavioural_cloning, gail
from gailjax.envs import ENV_NAMES, EnvSpec, make
from gailjax.experts import zoo_expert
from gailjax.metrics import (
    ReturnStats,
    evaluate,
    fidelity,
    fidelity_batch,
    fidelity_on_trajectories,
    trajectory_similarity,
)
from gailjax.policies import (
    Expert,
    Policy,
    controller,
    expert_from_flax,
    expert_from_function,
    expert_from_numpy,
    from_function,
)
from gailjax.protocol import Evaluation, evaluate_tree, evaluate_trees, expert_test_set
from gailjax.refinement import Refined, refine
from gailjax.rollout import Dataset, Trajectories, rollout_batch, to_dataset
from gailjax.trees import TreeArrays, as_policy, compile_tree, fit, predict, predict_one, rules

__version__ = "0.1.0"

__all__ = [
    "ENV_NAMES",
    "Candidate",
    "Dataset",
    "EnvSpec",
    "Expert",
    "Extraction",
    "GAILConfig",
    "Policy",
    "Refined",
    "ReturnStats",
    "Trajectories",
    "TreeArrays",
    "Evaluation",
    "algorithms",
    "as_policy",
    "behavioural_cloning",
    "compile_tree",
    "controller",
    "envs",
    "evaluate",
    "expert_from_flax",
    "expert_from_function",
    "expert_from_numpy",
    "experts",
    "evaluate_tree",
    "evaluate_trees",
    "expert_test_set",
    "fidelity",
    "fidelity_batch",
    "fidelity_on_trajectories",
    "fit",
    "gail",
    "from_function",
    "make",
    "metrics",
    "policies",
    "protocol",
    "predict",
    "predict_one",
    "refine",
    "refinement",
    "rollout",
    "rollout_batch",
    "rules",
    "to_dataset",
    "trajectory_similarity",
    "trees",
    "zoo_expert",
]
