"""gailjax: readable decision trees extracted from black-box RL policies, with batched JAX
rollouts and vectorised fidelity."""

from gailjax import (
    algorithms,
    envs,
    experts,
    export,
    job,
    metrics,
    policies,
    protocol,
    refinement,
    rollout,
    trees,
)
from gailjax.algorithms import (
    ALGORITHMS,
    AggreVaTeConfig,
    BCConfig,
    Candidate,
    DAggerConfig,
    Extraction,
    GAILConfig,
    VIPERConfig,
    aggrevate,
    behavioural_cloning,
    dagger,
    gail,
    viper,
)
from gailjax.diagnostics import count_compilations
from gailjax.envs import ENV_NAMES, EnvSpec, make
from gailjax.experts import expert_from_sb3, zoo_expert
from gailjax.export import to_gymnasium_policy
from gailjax.job import Result, extract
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
    "ALGORITHMS",
    "ENV_NAMES",
    "AggreVaTeConfig",
    "BCConfig",
    "Candidate",
    "DAggerConfig",
    "Dataset",
    "EnvSpec",
    "Expert",
    "Extraction",
    "GAILConfig",
    "Policy",
    "Refined",
    "Result",
    "ReturnStats",
    "Trajectories",
    "TreeArrays",
    "VIPERConfig",
    "Evaluation",
    "aggrevate",
    "algorithms",
    "as_policy",
    "behavioural_cloning",
    "compile_tree",
    "controller",
    "count_compilations",
    "dagger",
    "envs",
    "evaluate",
    "expert_from_flax",
    "expert_from_function",
    "expert_from_numpy",
    "expert_from_sb3",
    "experts",
    "export",
    "evaluate_tree",
    "evaluate_trees",
    "expert_test_set",
    "extract",
    "fidelity",
    "fidelity_batch",
    "fidelity_on_trajectories",
    "fit",
    "gail",
    "from_function",
    "job",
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
    "to_gymnasium_policy",
    "trajectory_similarity",
    "trees",
    "viper",
    "zoo_expert",
]
