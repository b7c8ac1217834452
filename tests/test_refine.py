"""Return-driven refinement: better return from a bad tree, the structure kept, the same seed
the same tree, and no search or selection episode among the evaluation episodes."""

import jax
import numpy as np
import pytest

import gailjax as gj
from gailjax import protocol, refinement, rollout, trees
from gailjax.algorithms import behavioural_cloning
from gailjax.errors import GailjaxError

ENV = "CartPole-v1"
# the defaults' shapes (population, episodes, selection episodes), so every test and the CLI
# share one compiled search; fewer generations and evaluation episodes
SMALL = dict(population=32, generations=12, episodes=16, selection_episodes=300, n_eval_episodes=20)


@pytest.fixture(scope="module")
def expert():
    return gj.zoo_expert(ENV)


@pytest.fixture(scope="module")
def extraction(expert):
    return behavioural_cloning(ENV, expert, depth=1, n_expert_episodes=2, seed=0)


def _shifted(extraction, shift_in_std: float):
    """The extraction's depth-1 tree with its threshold moved ``shift_in_std`` feature stds."""
    arrays = extraction.arrays
    feature = int(arrays.feature[0])
    std = float(np.asarray(extraction.expert_data.states)[:, feature].std())
    moved = arrays.replace(threshold=arrays.threshold.at[0].add(np.float32(shift_in_std * std)))
    return trees.with_parameters(extraction.tree, moved)


def _structure(tree):
    t = tree.tree_
    return t.feature.tolist(), t.children_left.tolist(), t.children_right.tolist()


def test_a_threshold_moved_away_is_brought_back_and_the_structure_is_kept(expert, extraction):
    assert bool(extraction.arrays.is_split[0])  # a real split to move
    bad = _shifted(extraction, 1.5)
    result = refinement.refine(ENV, bad, expert, seed=0, sigma=0.3, learning_rate=0.2, **SMALL)
    # the same evaluation episodes before and after (paired); the bad tree falls early
    assert result.before.reward.n_episodes == result.after.reward.n_episodes == 20
    assert result.after.reward.mean > result.before.reward.mean + 30
    assert result.selected != "original"
    assert set(result.selection_returns) >= {"original", "final centre"}
    assert len(result.history) == SMALL["generations"]
    # structure: the same features and splits; only the threshold moved
    assert _structure(result.tree) == _structure(bad)
    np.testing.assert_array_equal(result.arrays.feature, trees.compile_tree(bad).feature)
    np.testing.assert_array_equal(result.arrays.is_split, trees.compile_tree(bad).is_split)
    assert float(result.arrays.threshold[0]) != float(trees.compile_tree(bad).threshold[0])
    # the refined estimator predicts exactly as its compiled arrays
    states = np.random.default_rng(1).normal(size=(2000, 4)).astype(np.float32) * 0.3
    np.testing.assert_array_equal(result.tree.predict(states), trees.predict(result.arrays, states))
    # before is the protocol's record of the bad tree itself
    test_set = protocol.expert_test_set(ENV, expert, 0, 100)
    key = protocol.evaluation_key(0)
    direct, _ = protocol.evaluate_trees(
        ENV, expert, [bad, bad], [key, key], test_set, n_episodes=20
    )
    assert direct.record.reward.mean == result.before.reward.mean
    assert direct.record.fidelity_expert_states == result.before.fidelity_expert_states


def test_same_seed_same_tree_and_another_seed_searches_elsewhere(expert, extraction):
    bad = _shifted(extraction, 1.5)
    a = refinement.refine(ENV, bad, expert, seed=4, learning_rate=0.2, **SMALL)
    b = refinement.refine(ENV, bad, expert, seed=4, learning_rate=0.2, **SMALL)
    np.testing.assert_array_equal(a.arrays.threshold, b.arrays.threshold)
    np.testing.assert_array_equal(a.arrays.leaf_action, b.arrays.leaf_action)
    assert a.history == b.history and a.selected == b.selected
    c = refinement.refine(ENV, bad, expert, seed=5, learning_rate=0.2, **SMALL)
    assert c.history != a.history


def test_leaf_search_repairs_a_tree_that_always_pushes_left(expert, extraction):
    arrays = extraction.arrays
    always_left = trees.with_parameters(
        extraction.tree, arrays.replace(leaf_action=arrays.leaf_action * 0)
    )
    assert set(trees.predict(always_left, np.zeros((1, 4), np.float32))) == {0}
    plain = refinement.refine(ENV, always_left, expert, seed=0, **SMALL)
    # thresholds alone cannot help a tree whose leaves agree: no gradient, the original stays
    assert plain.after.reward.mean == plain.before.reward.mean
    assert plain.before.reward.mean < 15
    with_leaves = refinement.refine(
        ENV, always_left, expert, seed=0, leaves=True, learning_rate=0.2, **SMALL
    )
    assert with_leaves.after.reward.mean > plain.after.reward.mean + 30
    assert len(set(np.asarray(with_leaves.arrays.leaf_action).tolist())) == 2
    assert _structure(with_leaves.tree) == _structure(always_left)


def test_search_and_selection_episodes_are_not_evaluation_or_test_episodes(
    expert, extraction, monkeypatch
):
    starts = {"search": set(), "selection": set(), "evaluation": set()}

    def rows(a):
        a = np.ascontiguousarray(np.asarray(a, np.float32))
        return {r.tobytes() for r in a.reshape(-1, a.shape[-1])}

    real_stack, real_measure, real_rollout = (
        refinement._stack_returns_jit,
        protocol._measure_stack_jit,
        rollout._rollout_jit,
    )

    def measure_spy(env, expert_, arrays, keys, test_set, n_episodes, tolerance):
        out = real_measure(
            env, expert_, arrays, keys, test_set, n_episodes=n_episodes, tolerance=tolerance
        )
        starts["evaluation"] |= rows(np.asarray(out[0].obs)[:, :, 0])
        return out

    def rollout_spy(env, policy, key, n_episodes, **kwargs):  # test set, expert episodes
        traj = real_rollout(env, policy, key, n_episodes, **kwargs)
        starts["evaluation"] |= rows(np.asarray(traj.obs)[:, 0])
        return traj

    def stack_spy(env, arrays, key, n_episodes):
        returns, first = real_stack(env, arrays, key, n_episodes)
        is_search = arrays.leaf_action.shape[0] == SMALL["population"] + 1  # with the centre
        phase = "search" if is_search else "selection"
        starts[phase] |= rows(first)
        return returns, first

    monkeypatch.setattr(refinement, "_stack_returns_jit", stack_spy)
    monkeypatch.setattr(protocol, "_measure_stack_jit", measure_spy)
    monkeypatch.setattr(rollout, "_rollout_jit", rollout_spy)
    refinement.refine(ENV, extraction, expert, seed=2, **SMALL)
    search, selection, evaluation = starts["search"], starts["selection"], starts["evaluation"]
    assert len(search) == SMALL["generations"] * SMALL["episodes"]  # fresh each generation
    assert len(selection) == SMALL["selection_episodes"]
    assert len(evaluation) == 20 + 100  # evaluation episodes (tree and expert), test set
    assert not search & evaluation
    assert not selection & evaluation
    assert not search & selection
    # the ES draws only from the training and algorithm streams of the seed
    keys = protocol.algorithm_keys(2)
    first_generation = jax.random.fold_in(
        jax.random.fold_in(keys.training, refinement.REFINE_TAG), 0
    )
    expected = rollout.rollout(ENV, gj.as_policy(extraction.arrays), first_generation, 16)
    assert rows(np.asarray(expected.obs)[:, 0]) <= search


def test_bad_arguments_say_what_is_wrong(expert, extraction):
    with pytest.raises(GailjaxError, match="population"):
        refinement.refine(ENV, extraction, expert, seed=0, population=7)
    with pytest.raises(GailjaxError, match="sigma"):
        refinement.refine(ENV, extraction, expert, seed=0, sigma=0.0)
    with pytest.raises(GailjaxError, match="extraction_or_tree"):
        refinement.refine(ENV, "a tree", expert, seed=0)
    with pytest.raises(GailjaxError, match="weights"):
        refinement.refine(ENV, extraction, expert, seed=0, weights=True)  # an axis tree
    with pytest.raises(GailjaxError, match="min_z"):
        refinement.refine(ENV, extraction, expert, seed=0, min_z=-1.0)
    with pytest.raises(GailjaxError, match="seed"):
        refinement.refine(ENV, extraction, expert, seed=-1)


def test_with_parameters_round_trips_and_rejects_another_structure(extraction):
    depth3 = behavioural_cloning(ENV, gj.zoo_expert(ENV), depth=3, n_expert_episodes=2, seed=0)
    arrays = depth3.arrays
    moved = arrays.replace(
        threshold=arrays.threshold + np.float32(0.01) * np.asarray(arrays.is_split)
    )
    rebuilt = trees.with_parameters(depth3.tree, moved)
    again = trees.compile_tree(rebuilt, arrays.max_depth)
    np.testing.assert_array_equal(again.threshold, moved.threshold)
    np.testing.assert_array_equal(again.leaf_action, moved.leaf_action)
    states = np.random.default_rng(0).normal(size=(3000, 4)).astype(np.float32) * 0.2
    np.testing.assert_array_equal(rebuilt.predict(states), trees.predict(moved, states))
    assert _structure(rebuilt) == _structure(depth3.tree)
    other = arrays.replace(feature=(arrays.feature + 1) % 4)
    with pytest.raises(GailjaxError, match="structure"):
        trees.with_parameters(depth3.tree, other)
    layout = trees.heap_layout(depth3.tree)
    assert len(layout.split_node) == depth3.arrays.n_leaves - 1
    assert np.all(np.asarray(arrays.is_split)[layout.split_heap])


@pytest.mark.slow  # a whole `gailjax extract` (its own compiled evaluation), about 10 s
def test_cli_extract_refine_prints_and_writes_before_and_after(tmp_path, capsys):
    import json

    from gailjax import cli

    out = tmp_path / "run"
    argv = ["extract", "--algo", "bc", "--env", ENV, "--depth", "1", "--n-expert-episodes", "2"]
    assert cli.main([*argv, "--n-eval-episodes", "20", "--refine", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    results = json.loads((out / "results.json").read_text())
    refined = results["refinement"]
    assert refined["after"] == results["metrics"]  # the refined tree is the folder's result
    assert refined["after"]["reward"]["n_episodes"] == 20
    assert f"reward {refined['after']['reward']['mean']:.2f}" in printed
    assert "refinement before" in printed and "refinement after" in printed
    tree = trees.tree_from_json(json.loads((out / "tree.json").read_text()))
    assert (
        trees.rules(tree, gj.make(ENV).feature_names, gj.make(ENV).action_names)
        == ((out / "rules.txt").read_text().strip())
        == refined["rules"]
    )
    assert (out / "unrefined_tree.json").exists() and (out / "unrefined_rules.txt").exists()


def test_a_result_refines_as_its_parts_do():
    result = gj.extract(ENV, "zoo", gj.BCConfig(depth=1, n_expert_episodes=2), n_eval_episodes=20)
    small = {**SMALL, "generations": 2}
    del small["n_eval_episodes"]
    alone = gj.refine(result, **small)
    parts = gj.refine(
        result.env,
        result.extraction,
        result.expert,
        seed=result.seed,
        n_eval_episodes=result.n_eval_episodes,
        test_set=result.evaluated.test_set,
        tolerance=result.tolerance,
        **small,
    )
    assert alone.before.to_dict() == parts.before.to_dict()
    assert alone.after.to_dict() == parts.after.to_dict()
    # the result's own episodes and test set
    assert alone.before.to_dict() == result.record.to_dict()
    assert alone.selected == parts.selected
    assert trees.rules(alone.arrays) == trees.rules(parts.arrays)
    with pytest.raises(GailjaxError, match="extraction_or_tree"):
        gj.refine(result, result.extraction)
