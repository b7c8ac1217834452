"""``gailjax envs``: the built-in environments, their features, actions and zoo experts."""

from __future__ import annotations


def run(args) -> int:
    from gailjax import envs
    from gailjax.experts import zoo

    for name in envs.ALL_ENV_NAMES:
        spec = envs.make(name)
        print(f"{name}  (episodes up to {spec.max_steps} steps)")
        print(f"  features: {', '.join(spec.feature_names)}")
        print(f"  actions:  {spec.action_space.describe()}")
        path = zoo.zoo_path(name)
        if path.exists():
            meta = zoo.read_metadata(path)
            ev = meta["evaluation"]
            kind = "TD3" if meta["format"] == zoo.TD3_FORMAT else "DQN"
            print(
                f"  zoo expert: {kind}, return {ev['mean']:.2f} +- {ev['std']:.2f} over "
                f"{ev['n_episodes']} episodes"
            )
    for name, file in zoo.SB3_ZOO.items():
        spec = envs.make(name)
        record = zoo.sb3_record(name)["score"]
        print(f"{name}  (stepped on the host; episodes up to {spec.max_steps} steps)")
        print(f"  features: {', '.join(spec.feature_names)}")
        print(f"  actions:  {spec.action_space.describe()}")
        print(
            f"  zoo expert: SB3 PPO ({file}), return {record['mean']:.2f} +- {record['std']:.2f} "
            f"over {record['episodes']} gymnasium episodes"
        )
    print(
        "\nAlso: any gymnax id (gymnax.registered_envs; features x0, x1, ...) and any "
        "registered gymnasium id (LunarLander-v3, ...), stepped on the host; "
        "'gymnasium:CartPole-v1' steps a JAX-native one on the host."
    )
    return 0
