"""DAgger, VIPER and AggreVaTe: each improves on its start, deterministically; the pieces that
make them (mixtures, Q-gap weights, branched cost-to-go) checked by hand."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gailjax import envs, metrics, policies, trees
from gailjax.algorithms import aggrevate, beta_schedule, dagger, viper
from gailjax.algorithms.aggrevate import branch_returns
from gailjax.algorithms.viper import q_gap_weights, resample, successive_halving
from gailjax.experts import zoo


@pytest.fixture(scope="module")
def expert():
    return zoo.zoo_expert("CartPole-v1")


def linear_q(obs):
    """Q-values of the closed-form CartPole controller: a depth-3 tree fitted on one of its
    episodes falls within ~40 steps, so there is room to improve on the first tree."""
    score = obs[2] + 0.5 * obs[3] + 0.01 * obs[0] + 0.1 * obs[1]
    return jnp.stack([-score, score])


LINEAR = policies.expert_from_function(linear_q, obs_dim=4, n_actions=2, name="linear q")
RUNS = {
    "dagger": lambda seed: dagger(
        "CartPole-v1",
        LINEAR,
        depth=3,
        iterations=4,
        episodes_per_iteration=1,
        selection_episodes=20,
        seed=seed,
    ),
    "viper": lambda seed: viper(
        "CartPole-v1",
        LINEAR,
        depth=3,
        iterations=4,
        episodes_per_iteration=1,
        sample_budget=2000,
        selection_episodes=20,
        seed=seed,
    ),
    "aggrevate": lambda seed: aggrevate(
        "CartPole-v1",
        zoo.zoo_expert("CartPole-v1"),
        depth=3,
        iterations=4,
        n_rollins=128,
        selection_episodes=20,
        seed=seed,
    ),
}


@pytest.mark.parametrize("name", list(RUNS))
def test_beats_its_starting_tree_and_is_deterministic(name):
    a = RUNS[name](0)
    b = RUNS[name](0)
    for x, y in zip(jax.tree.leaves(a.arrays), jax.tree.leaves(b.arrays), strict=True):
        np.testing.assert_array_equal(x, y)
    assert [c.reward.mean for c in a.candidates] == [c.reward.mean for c in b.candidates]
    assert a.algorithm == name and len(a.candidates) == 4
    assert a.action_space == envs.make("CartPole-v1").action_space  # every extractor records it
    # on the same fresh episodes, the selected tree beats the first iteration's
    first = metrics.episode_returns("CartPole-v1", trees.as_policy(a.candidates[0].arrays), 77, 100)
    chosen = metrics.episode_returns("CartPole-v1", a.policy, 77, 100)
    assert chosen.mean > first.mean + 50


def test_beta_schedules():
    assert [beta_schedule("exponential", i, 4, 0.0, 0.5) for i in range(4)] == [
        1.0,
        0.5,
        0.25,
        0.125,
    ]
    assert [beta_schedule("linear", i, 4, 0.0, 0.5) for i in range(4)] == [1.0, 0.75, 0.5, 0.25]
    assert [beta_schedule("constant", i, 4, 0.3, 0.5) for i in range(3)] == [1.0, 0.3, 0.3]
    with pytest.raises(ValueError, match="beta_schedule"):
        beta_schedule("cosine", 1, 4, 0.0, 0.5)


def test_mixture_policy():
    left = policies.from_function(lambda o: jnp.int32(0), name="left")
    right = policies.from_function(lambda o: jnp.int32(1), name="right")
    states = jnp.zeros((20_000, 4))
    for beta, share_left in ((1.0, 1.0), (0.0, 0.0), (0.3, 0.3)):
        acts = metrics.policy_actions(
            policies.mixture(left, right, beta), states, jax.random.key(0)
        )
        assert abs(float((acts == 0).mean()) - share_left) < 0.01


def test_viper_weights_are_the_q_gap_and_resampling_follows_them():
    # hand-made expert: Q(s) = [0, s0, -s0]; the gap is 2 |s0|
    expert = policies.expert_from_function(
        lambda o: jnp.stack([0.0 * o[0], o[0], -o[0]]), obs_dim=2, n_actions=3
    )
    states = np.array([[0.0, 5.0], [1.0, 0.0], [-3.0, 1.0], [0.5, 2.0]], np.float32)
    w = q_gap_weights(expert, states)
    np.testing.assert_allclose(w, [0.0, 2.0, 6.0, 1.0])
    draws = resample(jax.random.key(0), w, 90_000)
    np.testing.assert_allclose(np.bincount(draws, minlength=4) / 90_000, w / w.sum(), atol=0.01)


def test_successive_halving_picks_the_best_tree(expert):
    env = envs.make("CartPole-v1")
    data = metrics.rollout("CartPole-v1", expert, 0, 5)
    mask = np.asarray(data.mask)
    X, y = np.asarray(data.obs)[mask], np.asarray(data.actions)[mask]
    good = trees.compile_tree(trees.fit(X, y, max_depth=3), 3)
    bad = [
        trees.compile_tree(trees.fit(X[:40], np.arange(40) % 2, max_depth=3, random_state=i), 3)
        for i in range(4)
    ]
    winner, evaluations = successive_halving(env, bad[:2] + [good] + bad[2:], jax.random.key(1), 20)
    assert winner == 2
    assert evaluations[2].mean == max(e.mean for e in evaluations.values())


@pytest.mark.parametrize("name", ["CartPole-v1", "MountainCar-v0"])
def test_branched_cost_to_go_equals_direct_rollouts(name):
    env = envs.make(name)
    expert = zoo.zoo_expert(name)
    traj = metrics.rollout(name, expert, 3, 3, record_states=True)
    t = np.array([5, 40, 90]) % np.asarray(traj.lengths)
    rows = np.arange(3)
    states = jax.tree.map(lambda leaf: leaf[rows, t], traj.env_states)
    obs = np.asarray(traj.obs)[rows, t]
    q = np.asarray(
        jax.jit(branch_returns)(env, expert, jnp.asarray(obs), states, jax.random.key(0))
    )
    step = jax.jit(lambda s, a: env.env.step_env(jax.random.key(0), s, a, env.params))
    act = jax.jit(lambda o: expert.act(o, None))
    for b in range(3):
        for a in range(env.n_actions):
            state = jax.tree.map(lambda leaf, b=b: leaf[b], states)
            total, action = 0.0, a
            while True:  # the copied state, action a, then the expert to the end
                o, state, r, terminated, _ = step(state, action)
                total += float(r)
                if bool(terminated) or bool(env.env.is_truncated(state, env.params)):
                    break
                action = act(o)
            assert q[b, a] == total, (b, a, q[b, a], total)
    assert q.shape == (3, env.n_actions)


def test_bad_inputs(expert):
    with pytest.raises(ValueError, match="needs the expert's action values"):
        viper("CartPole-v1", policies.controller("CartPole-v1"))
    with pytest.raises(ValueError, match="iterations"):
        dagger("CartPole-v1", expert, iterations=0)
    with pytest.raises(ValueError, match="beta and decay"):
        dagger("CartPole-v1", expert, beta=1.5)
    with pytest.raises(ValueError, match="depth: a tree needs depth >= 1"):
        aggrevate("CartPole-v1", expert, depth=0)
    with pytest.raises(ValueError, match="beta and decay"):
        aggrevate("CartPole-v1", expert, decay=2.0)
    with pytest.raises(ValueError, match="min_weight"):
        aggrevate("CartPole-v1", expert, min_weight=-1.0)
    with pytest.raises(ValueError, match="takes observations of size 4"):
        aggrevate("Acrobot-v1", expert)


def test_dagger_labels_every_visited_state_with_the_expert_and_aggregates(expert):
    from gailjax.algorithms import behavioural_cloning

    ex = dagger(
        "CartPole-v1",
        LINEAR,
        depth=2,
        iterations=3,
        episodes_per_iteration=2,
        selection_episodes=5,
        seed=1,
    )
    np.testing.assert_array_equal(
        ex.expert_data.actions, np.asarray(metrics.label_states(LINEAR, ex.expert_data.states))
    )
    sizes = [h["n_pairs"] for h in ex.history]
    assert sizes[-1] == len(ex.expert_data) and (np.diff(sizes) >= 2).all()
    # iteration 1 is the expert alone: BC's two episodes of the same seed
    bc = behavioural_cloning("CartPole-v1", LINEAR, depth=2, n_expert_episodes=2, seed=1)
    assert sizes[0] == len(bc.expert_data)
    np.testing.assert_array_equal(ex.expert_data.states[: sizes[0]], bc.expert_data.states)
    # later iterations roll out the mixture: states the expert alone did not visit
    assert not np.isin(ex.expert_data.states[sizes[0] :, 0], bc.expert_data.states[:, 0]).all()


def test_viper_labels_every_visited_state_with_the_expert_and_aggregates():
    ex = viper(
        "CartPole-v1", LINEAR, depth=2, iterations=3, episodes_per_iteration=2, sample_budget=500,
        selection_episodes=5, seed=1,
    )  # fmt: skip
    np.testing.assert_array_equal(
        ex.expert_data.actions, np.asarray(metrics.label_states(LINEAR, ex.expert_data.states))
    )
    sizes = [h["n_pairs"] for h in ex.history]  # before each iteration's own rollouts
    assert (np.diff(sizes) >= 2).all() and len(ex.expert_data) >= sizes[-1] + 2
    assert all(h["n_unique_drawn"] <= min(500, h["n_pairs"]) for h in ex.history)
