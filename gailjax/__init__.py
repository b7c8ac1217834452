"""gailjax: readable decision trees extracted from black-box RL policies, with batched JAX
rollouts and vectorised fidelity."""

import importlib
import importlib.util

_WHERE = {  # each public name and the module it lives in: imported on first use
    "algorithms": "gailjax.algorithms",
    "envs": "gailjax.envs",
    "experts": "gailjax.experts",
    "export": "gailjax.export",
    "job": "gailjax.job",
    "metrics": "gailjax.metrics",
    "policies": "gailjax.policies",
    "protocol": "gailjax.protocol",
    "refinement": "gailjax.refinement",
    "rollout": "gailjax.rollout",
    "trees": "gailjax.trees",
    "ALGORITHMS": "gailjax.algorithms",
    "AggreVaTeConfig": "gailjax.settings",
    "BCConfig": "gailjax.settings",
    "Candidate": "gailjax.algorithms",
    "DAggerConfig": "gailjax.settings",
    "Extraction": "gailjax.algorithms",
    "GAILConfig": "gailjax.settings",
    "VIPERConfig": "gailjax.settings",
    "aggrevate": "gailjax.algorithms",
    "behavioural_cloning": "gailjax.algorithms",
    "dagger": "gailjax.algorithms",
    "gail": "gailjax.algorithms",
    "viper": "gailjax.algorithms",
    "count_compilations": "gailjax.diagnostics",
    "ALL_ENV_NAMES": "gailjax.settings",
    "CONTINUOUS_ENV_NAMES": "gailjax.settings",
    "ENV_NAMES": "gailjax.settings",
    "EnvSpec": "gailjax.envs",
    "Box": "gailjax.spaces",
    "Discrete": "gailjax.spaces",
    "spaces": "gailjax.spaces",
    "make": "gailjax.envs",
    "expert_from_sb3": "gailjax.experts",
    "zoo_expert": "gailjax.experts",
    "to_gymnasium_policy": "gailjax.export",
    "Result": "gailjax.job",
    "extract": "gailjax.job",
    "ActionAgreement": "gailjax.metrics",
    "ReturnStats": "gailjax.metrics",
    "action_agreement": "gailjax.metrics",
    "episode_returns": "gailjax.metrics",
    "evaluate": "gailjax.metrics",  # the old name of episode_returns (kept for one release)
    "fidelity": "gailjax.metrics",
    "fidelity_batch": "gailjax.metrics",
    "fidelity_on_trajectories": "gailjax.metrics",
    "trajectory_similarity": "gailjax.metrics",
    "ContinuousExpert": "gailjax.policies",
    "Expert": "gailjax.policies",
    "Policy": "gailjax.policies",
    "continuous_expert_from_flax": "gailjax.constructors",
    "continuous_expert_from_function": "gailjax.constructors",
    "continuous_expert_from_numpy": "gailjax.constructors",
    "controller": "gailjax.policies",
    "expert_from_flax": "gailjax.constructors",
    "expert_from_function": "gailjax.constructors",
    "expert_from_numpy": "gailjax.constructors",
    "from_function": "gailjax.policies",
    "Evaluation": "gailjax.protocol",
    "evaluate_tree": "gailjax.protocol",
    "evaluate_trees": "gailjax.protocol",
    "expert_test_set": "gailjax.protocol",
    "Refined": "gailjax.refinement",
    "refine": "gailjax.refinement",
    "Dataset": "gailjax.rollout",
    "Trajectories": "gailjax.rollout",
    "rollout_batch": "gailjax.rollout",
    "to_dataset": "gailjax.rollout",
    "TreeArrays": "gailjax.trees",
    "as_policy": "gailjax.trees",
    "compile_tree": "gailjax.trees",
    "fit": "gailjax.trees",
    "predict": "gailjax.trees",
    "predict_one": "gailjax.trees",
    "rules": "gailjax.trees",
}


def __getattr__(name: str):
    """The public names load lazily, so ``import gailjax`` (and ``gailjax --help``) does not
    import JAX, scikit-learn or gymnax until a name that needs them is used."""
    module = _WHERE.get(name)
    if module is None:  # any other submodule (gailjax.costs, gailjax.checks, ...)
        if name.startswith("_") or importlib.util.find_spec(f"gailjax.{name}") is None:
            raise AttributeError(f"module 'gailjax' has no attribute {name!r}")
        module = f"gailjax.{name}"
    if module == f"gailjax.{name}":
        value = importlib.import_module(module)
    else:
        value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(_WHERE))


__version__ = "0.1.0"

__all__ = sorted(_WHERE)
