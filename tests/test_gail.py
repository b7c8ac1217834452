"""GAIL with decision trees: each option does what it says, deterministically, compiled once."""

import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gailjax import costs, discriminator, envs, metrics, policies, rollout, trees
from gailjax.algorithms import GAILConfig, gail
from gailjax.diagnostics import count_compilations
from gailjax.experts import zoo

gail_module = sys.modules["gailjax.algorithms.gail"]
ALL_ON = dict(
    own_generator_trajectories=True,
    access_to_expert=True,
    sample_with_cost=True,
    discriminate_with_cost=True,
)
SMALL = dict(depth=2, epochs=3, disc_steps=25, selection_episodes=8)
ONE_DEEP = {**SMALL, "depth": 1}


@pytest.fixture(scope="module")
def cartpole_expert():
    return zoo.zoo_expert("CartPole-v1")


def _same_tree(a, b):
    return all(
        np.array_equal(x, y)
        for x, y in zip(jax.tree.leaves(a.arrays), jax.tree.leaves(b.arrays), strict=True)
    )


def test_same_seed_same_tree(cartpole_expert):
    config = GAILConfig(**SMALL, **ALL_ON)
    a = gail("CartPole-v1", cartpole_expert, config, seed=1)
    b = gail("CartPole-v1", cartpole_expert, config, seed=1)
    assert _same_tree(a, b)
    np.testing.assert_array_equal(a.tree.tree_.threshold, b.tree.tree_.threshold)
    assert [c.reward.mean for c in a.candidates] == [c.reward.mean for c in b.candidates]
    assert a.n_expert_pairs == b.n_expert_pairs
    c = gail("CartPole-v1", cartpole_expert, config, seed=2)
    assert [x.reward.mean for x in a.candidates] != [x.reward.mean for x in c.candidates]


def test_follow_the_leader_returns_the_best_candidate(cartpole_expert):
    ex = gail("CartPole-v1", cartpole_expert, GAILConfig(**SMALL, early_stop=False), seed=0)
    assert ex.candidates[0].label == "start"  # the starting tree competes too
    assert len(ex.candidates) == SMALL["epochs"] + 1
    means = [c.reward.mean for c in ex.candidates]
    best = ex.candidates[int(np.argmax(means))]
    assert ex.config["selected"] == best.label and ex.tree is best.tree
    assert max(means) > means[0]  # it learned something over the near-random start


def test_early_stop_exactly_when_a_tree_matches_the_expert():
    # an expert that a depth-1 tree represents almost exactly: refits come close to it
    expert = policies.expert_from_function(
        lambda o: jnp.stack([-o[3], o[3]]), obs_dim=4, n_actions=2, name="pole velocity"
    )
    config = GAILConfig(
        depth=1, epochs=4, disc_steps=20, selection_episodes=20, n_expert_episodes=5
    )
    runs = gail_module.gail_group("CartPole-v1", expert, [(config, s) for s in range(6)])
    for ex in runs:
        target = ex.config["expert_selection_reward"]
        matches = [
            c.reward.mean >= target["mean"] and c.reward.std <= target["std"] for c in ex.candidates
        ]
        # the rule: stop at the first candidate that matches the expert, and only then
        assert ex.config["stopped_early"] == any(matches)
        if any(matches):
            assert matches.index(True) == len(ex.candidates) - 1
            assert len(ex.history) == len(ex.candidates) - 1
        else:
            assert len(ex.candidates) == config.epochs + 1
    assert any(ex.config["stopped_early"] for ex in runs)
    assert not all(ex.config["stopped_early"] for ex in runs)


def test_access_to_expert_adds_exactly_the_visited_states_labelled_by_the_expert(cartpole_expert):
    env = envs.make("CartPole-v1")
    config = GAILConfig(**SMALL, access_to_expert=True, n_extra_episodes=2)
    statics = gail_module.GroupStatics.of([config], 3000)
    start = rollout.rollout(env, cartpole_expert, 0, 1)
    data = rollout.append_pairs(rollout.empty_buffer(3000, 4), start.obs, start.actions, start.mask)
    weak = trees.compile_tree(
        trees.fit(
            np.asarray(start.obs[0, :20]),
            np.asarray(start.actions[0, :20]) * 0 + np.arange(20) % 2,
            max_depth=2,
        )
    )
    key = jax.random.key(5)
    one = gail_module.stack_members  # a group of one member
    grown, unlabelled = gail_module.aggregate_group(
        env, cartpole_expert, one([weak]), one([data]), key[None], jnp.array([True]), statics
    )
    grown = jax.tree.map(lambda x: x[0], grown)
    assert int(unlabelled) == 0
    visited = rollout.rollout_batch(env, trees.as_policy(weak), key, 2)
    mask = np.asarray(visited.mask)
    n0, n_new = int(data.count), int(mask.sum())
    assert int(grown.count) == n0 + n_new
    np.testing.assert_array_equal(grown.states[:n0], data.states[:n0])
    # the same episodes (two compiled programs may round the last float32 bit differently)
    np.testing.assert_allclose(
        grown.states[n0 : n0 + n_new], np.asarray(visited.obs)[mask], rtol=1e-5, atol=1e-6
    )
    assert not np.asarray(grown.valid)[n0 + n_new :].any()
    new_states = jnp.asarray(grown.states[n0 : n0 + n_new])
    expert_labels = metrics.policy_actions(cartpole_expert, new_states, key)
    np.testing.assert_array_equal(grown.actions[n0 : n0 + n_new], expert_labels)
    assert not np.array_equal(expert_labels, np.asarray(visited.actions)[mask])  # not the tree's


def test_expert_set_grows_only_with_access_to_expert(cartpole_expert):
    # SMALL without options, and with all four: the programs of the tests above
    off = gail("CartPole-v1", cartpole_expert, GAILConfig(**SMALL), seed=0)
    on = gail("CartPole-v1", cartpole_expert, GAILConfig(**SMALL, **ALL_ON), seed=0)
    assert off.n_expert_pairs == 500  # one expert episode of CartPole
    assert on.n_expert_pairs > 500
    sizes = [h["n_expert_pairs"] for h in on.history]
    assert sizes == sorted(sizes) and sizes[0] == 500


def test_sample_with_cost_pool_is_a_weighted_resample(cartpole_expert):
    env = envs.make("CartPole-v1")
    start = rollout.rollout(env, cartpole_expert, 0, 1)
    # the shapes and program of test_same_seed_same_tree's runs (SMALL, every option compiled
    # in: 2000 rows), with only sample_with_cost on (which options are on is traced)
    data = rollout.append_pairs(rollout.empty_buffer(2000, 4), start.obs, start.actions, start.mask)
    tree = trees.compile_tree(
        trees.fit(np.asarray(start.obs[0]), np.asarray(start.actions[0]), max_depth=2), 2
    )
    config = GAILConfig(**SMALL, sample_with_cost=True)
    one = gail_module.stack_members  # a group of one member
    _, pool_states, _, keep, _ = gail_module.train_and_accept_group(
        env,
        cartpole_expert,
        one([tree]),
        one([discriminator.init(jax.random.key(0), 6)]),
        one([data]),
        jax.random.key(1)[None],
        jax.random.key(2)[None],
        gail_module.Flags.of([config]),
        jnp.array([True]),
        gail_module.GroupStatics.of([GAILConfig(**SMALL, **ALL_ON)], 2000),
    )
    pool_states, keep = np.asarray(pool_states)[0, :1000], np.asarray(keep)[0]  # the 2N draws
    unique = np.unique(pool_states, axis=0)
    assert len(unique) < 1000  # with replacement: duplicates
    c = np.asarray(costs.action_costs(cartpole_expert, jnp.asarray(pool_states)))
    c_all = np.asarray(costs.action_costs(cartpole_expert, data.states[:500]))
    assert c.mean() > c_all.mean()  # high-cost states are over-represented
    assert not np.asarray(keep)[1000:].any()  # nothing beyond the 2N draws is kept


def test_discriminate_with_cost_adds_the_cost_for_expert_and_generator_states(cartpole_expert):
    states = jnp.asarray(np.random.default_rng(0).normal(size=(50, 4)) * 0.1, jnp.float32)
    actions = jnp.arange(50, dtype=jnp.int32) % 2
    statics = gail_module.GroupStatics.of(
        [GAILConfig(discriminate_with_cost=True, cost="viper")], 500
    )
    x = gail_module.discriminator_inputs(cartpole_expert, states, actions, True, statics)
    assert x.shape == (50, 6)
    np.testing.assert_array_equal(x[:, :4], states)
    np.testing.assert_array_equal(x[:, 4], actions)
    np.testing.assert_allclose(x[:, 5], costs.action_costs(cartpole_expert, states, "viper"))
    # without the option (in a group where others use it), the cost column is exactly zero
    off = gail_module.discriminator_inputs(cartpole_expert, states, actions, False, statics)
    np.testing.assert_array_equal(off[:, :5], x[:, :5])
    assert not np.asarray(off[:, 5]).any()
    statics_no_cost = gail_module.GroupStatics.of([GAILConfig()], 500)
    np.testing.assert_array_equal(
        gail_module.discriminator_inputs(cartpole_expert, states, actions, False, statics_no_cost),
        off,
    )
    # the same function builds both sides in generate, so generator rows carry c(s) as well
    q = jax.vmap(cartpole_expert.values)(states)
    np.testing.assert_allclose(x[:, 5], q.max(1) - q.min(1), rtol=1e-6)


def test_next_state_pairing_really_shifts_the_pairs(cartpole_expert):
    # SMALL: the state-paired run shares its compiled programs with the tests above
    s = gail("CartPole-v1", cartpole_expert, GAILConfig(**SMALL, pairing="state"), seed=0)
    n = gail("CartPole-v1", cartpole_expert, GAILConfig(**SMALL, pairing="next_state"), seed=0)
    s, n = s.expert_data, n.expert_data
    # the same expert episode; next_state pairs each action with the state it led to
    np.testing.assert_array_equal(n.states[:-1], s.states[1:])
    np.testing.assert_array_equal(n.actions, s.actions)
    assert not np.array_equal(n.states, s.states)


def test_later_epochs_and_runs_compile_nothing(cartpole_expert):
    # a run of 1 epoch compiles what one of 6 needs, own rollouts and cost draws included
    # (no access_to_expert: the buffer does not grow with the epochs); depth 1, so that the
    # lockstep test's members alone below reuse these programs
    options = dict(ALL_ON, access_to_expert=False)
    one_epoch, six = ({**ONE_DEEP, **options, "epochs": n} for n in (1, 6))
    gail("CartPole-v1", cartpole_expert, GAILConfig(**one_epoch), seed=0)
    with count_compilations() as compiled:
        gail("CartPole-v1", cartpole_expert, GAILConfig(**six), seed=1)
    assert compiled[0] == 0
    config = GAILConfig(**SMALL, **ALL_ON)  # compiled by test_same_seed_same_tree, or now
    gail("CartPole-v1", cartpole_expert, config, seed=0)
    with count_compilations() as compiled:
        gail("CartPole-v1", cartpole_expert, config, seed=3)
    assert compiled[0] == 0


def test_bad_inputs(cartpole_expert):
    with pytest.raises(ValueError, match="depth: a tree needs depth >= 1"):
        GAILConfig(depth=0)
    with pytest.raises(ValueError, match="cost: expected one of"):
        GAILConfig(cost="q-gap")
    with pytest.raises(ValueError, match="epochs"):
        GAILConfig(epochs=0)
    with pytest.raises(ValueError, match="needs the expert's action values"):
        gail("CartPole-v1", policies.controller("CartPole-v1"), GAILConfig(sample_with_cost=True))
    with pytest.raises(ValueError, match="takes observations of size 4, but MountainCar-v0"):
        gail("MountainCar-v0", cartpole_expert, GAILConfig())


def test_a_lockstep_group_gives_each_member_its_own_run(cartpole_expert):
    # mixed depths and options in one group, in a buffer larger than any member needs (as the
    # sweep gives every GAIL task of an env); each member as if it had run alone, the last one
    # without the own rollouts and costs that the group compiles in. Alone, each reuses the
    # programs of a test above (the later-epochs test's, test_same_seed_same_tree's and the
    # follow-the-leader test's): which options are on is traced
    members = [
        (GAILConfig(**ONE_DEEP, own_generator_trajectories=True, discriminate_with_cost=True), 0),
        (GAILConfig(**SMALL, **ALL_ON), 1),
        (GAILConfig(**SMALL), 1),
    ]
    together = gail_module.gail_group("CartPole-v1", cartpole_expert, members, capacity=2600)
    for (config, seed), ex in zip(members, together, strict=True):
        alone = gail("CartPole-v1", cartpole_expert, config, seed=seed)
        assert [c.label for c in ex.candidates] == [c.label for c in alone.candidates]
        assert ex.n_expert_pairs == alone.n_expert_pairs
        assert ex.arrays.max_depth == config.depth
        assert [h["n_kept"] for h in ex.history] == [h["n_kept"] for h in alone.history]
        assert _same_tree(ex, alone)
    with pytest.raises(ValueError, match="must share 'epochs'"):
        gail_module.gail_group(
            "CartPole-v1", cartpole_expert, [(GAILConfig(epochs=2), 0), (GAILConfig(epochs=3), 0)]
        )
    with pytest.raises(ValueError, match="capacity: 1999 rows is below the 2000"):
        gail_module.gail_group("CartPole-v1", cartpole_expert, members, capacity=1999)


def test_follow_the_leader_on_hand_made_candidates():
    from gailjax.algorithms.base import Candidate, best_candidate, extraction_from_candidates

    X = np.array([[0.0, 0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]], np.float32)
    fitted = [trees.fit(X, [i % 2, (i + 1) % 2], max_depth=1) for i in range(4)]
    returns = [[1.0, 1.0], [5.0, 7.0], [6.0, 6.0], [2.0, 2.0]]  # means 1, 6, 6, 2
    candidates = [
        Candidate(f"c{i}", t, trees.compile_tree(t), metrics.return_stats(r))
        for i, (t, r) in enumerate(zip(fitted, returns, strict=True))
    ]
    assert best_candidate(candidates) == 1  # the highest mean; the earliest of a tie
    assert best_candidate(candidates[2:]) == 0
    ex = extraction_from_candidates(
        "hand", "CartPole-v1", candidates, config={}, expert_data=rollout.Dataset(X, np.zeros(2))
    )
    assert ex.config["selected"] == "c1" and ex.selected is candidates[1]
    assert ex.tree is fitted[1]  # the returned tree is the leader's, not the last one
    later = extraction_from_candidates(
        "hand", "CartPole-v1", candidates, config={}, expert_data=rollout.Dataset(X, np.zeros(2)),
        best=3,
    )  # fmt: skip
    assert later.tree is fitted[3]


def _one_member(env, expert, config, capacity):
    traj = rollout.rollout(env, expert, 0, 1)
    data = rollout.append_pairs(
        rollout.empty_buffer(capacity, env.obs_dim), traj.obs, traj.actions, traj.mask
    )
    flags = jax.tree.map(lambda x: x[0], gail_module.Flags.of([config]))
    return data, flags, gail_module.GroupStatics.of([config], capacity)


def test_acceptance_follows_the_discriminator(cartpole_expert):
    env = envs.make("CartPole-v1")
    config = GAILConfig(**SMALL)
    data, flags, statics = _one_member(env, cartpole_expert, config, 1000)
    tree = trees.compile_tree(
        trees.fit(np.asarray(data.states[:500]), np.asarray(data.actions[:500]), max_depth=2), 2
    )
    gen = gail_module.generate(env, cartpole_expert, tree, data, jax.random.key(1), flags, statics)
    params = discriminator.init(jax.random.key(0), gail_module.disc_input_dim(4)).params
    n = int(data.count)

    def kept_with_bias(bias):
        forced = jax.tree.map(lambda x: x, params)
        last = forced["params"]["Dense_2"]
        forced["params"]["Dense_2"] = {
            "kernel": jnp.zeros_like(last["kernel"]),
            "bias": jnp.full_like(last["bias"], bias),
        }
        _, _, keep, info = gail_module.accept(
            forced, data, gen, jax.random.key(2), flags.sample_with_cost, statics
        )
        return int(keep.sum()), float(info["mean_p_expert"])

    # the info's training accuracy is D's on the rows the discriminator trains on (past the
    # held-out 20%): train_and_accept_group takes it from here instead of computing D again
    _, _, _, info = gail_module.accept(
        params, data, gen, jax.random.key(2), flags.sample_with_cost, statics
    )
    p_e, p_g = (np.asarray(discriminator.prob_expert(params, x)) for x in (gen.expert_x, gen.gen_x))
    rows = np.asarray(gen.train_rows)
    assert rows.sum() == n - n // 5
    expected = ((p_e[rows] > 0.5).mean() + (p_g[rows] < 0.5).mean()) / 2
    assert float(info["disc_train_accuracy"]) == pytest.approx(expected)
    assert kept_with_bias(50.0) == (2 * n, 1.0)  # D = 1 everywhere: every valid pair
    assert kept_with_bias(-50.0)[0] == 0  # D = 0: none
    half, p = kept_with_bias(0.0)  # D = 1/2: about half of the 2N pairs
    assert p == pytest.approx(0.5) and abs(half - n) < 4 * np.sqrt(2 * n * 0.25)


def test_own_generator_trajectories_come_from_the_trees_own_rollouts(cartpole_expert):
    env = envs.make("CartPole-v1")
    config = GAILConfig(**SMALL, own_generator_trajectories=True)
    data, flags, statics = _one_member(env, cartpole_expert, config, 1000)
    X = np.zeros((2, 4), np.float32)
    push_left = trees.compile_tree(trees.fit(X, [0, 0], max_depth=2), 2)  # always action 0
    states, actions = gail_module.generator_pairs(
        env, push_left, data, jax.random.key(3), flags.own_generator_trajectories, statics
    )
    n = int(data.count)
    states, actions = np.asarray(states)[:n], np.asarray(actions)[:n]
    assert not (actions != 0).any()
    # pushing left from rest (|cart velocity| <= 0.05 at reset): every later state moves left,
    # and the episodes end within ~10 steps, so the N pairs span many of them
    assert (states[:, 1] <= 0.05).all() and (states[:, 1] < -0.1).mean() > 0.8
    starts = np.abs(states[:, 1]) <= 0.05
    assert starts.sum() > n / 15
    expert_states = np.asarray(data.states)[:n]
    assert (expert_states[:, 1] > 0.1).any()  # the expert's states are not like that
    # without the option: (s, T(s)) on the expert's own states
    off = jax.tree.map(lambda x: x, flags)._replace(own_generator_trajectories=jnp.asarray(False))
    states_off, actions_off = gail_module.generator_pairs(
        env, push_left, data, jax.random.key(3), off.own_generator_trajectories, statics
    )
    np.testing.assert_array_equal(np.asarray(states_off)[:n], expert_states)
    assert not np.asarray(actions_off).any()
