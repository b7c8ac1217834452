"""Oblique splits: a projection in front of the same heap walk, exact against scikit-learn on
the projected features, printed as weighted sums of at most two named features."""

import json
import pickle
import re

import jax.numpy as jnp
import numpy as np
import pytest

import gailjax as gj
from gailjax import refinement, rollout, trees
from gailjax.algorithms import behavioural_cloning
from gailjax.errors import GailjaxError

ENV = "CartPole-v1"
NAMES = ("cart position", "cart velocity", "pole angle", "pole angular velocity")


@pytest.fixture(scope="module")
def expert():
    return gj.zoo_expert(ENV)


@pytest.fixture(scope="module")
def data(expert):
    # 10 episodes: the same compiled rollout as behavioural_cloning's expert episodes below
    return rollout.to_dataset(rollout.rollout(ENV, expert, 3, 10))


def _boundary_states(tree, rng, n_per_split=4000):
    """States whose projected value on each split's direction lies within a few float32 steps
    of that split's threshold: where a different rounding or a fused multiply-add would show."""
    arrays = trees.compile_tree(tree)
    feature, weight = np.asarray(arrays.proj_feature), np.asarray(arrays.proj_weight)
    out = []
    for heap in np.flatnonzero(np.asarray(arrays.is_split)):
        d = int(arrays.feature[heap])
        t = float(arrays.threshold[heap])
        slots = np.flatnonzero(weight[d])
        x = (rng.normal(size=(n_per_split, 4)) * [1, 1, 0.1, 1]).astype(np.float32)
        if len(slots) >= 2:  # the last feature solved for, the others drawn
            fs, ws = feature[d, slots], weight[d, slots].astype(np.float64)
            rest = x[:, fs[:-1]].astype(np.float64) @ ws[:-1]
            x[:, fs[-1]] = ((t - rest) / ws[-1]).astype(np.float32)
        else:
            x[:, feature[d, slots[0]]] = np.float32(t)
        steps = rng.integers(-3, 4, size=n_per_split)
        column = feature[d, slots[-1]]
        for _ in range(3):  # walk each state up to 3 float32 steps either way
            up, down = steps > 0, steps < 0
            x[up, column] = np.nextafter(x[up, column], np.float32(np.inf))
            x[down, column] = np.nextafter(x[down, column], np.float32(-np.inf))
            steps = steps - np.sign(steps)
        out.append(x)
    return np.concatenate(out)


def _exactly_sklearn(tree, arrays, rng):
    """States around every split's boundary (and random ones), with the actions of sklearn's
    own walk on the projected features; the estimator and the compiled tree agree with them."""
    states = np.concatenate(
        [
            (rng.normal(size=(20000, 4)) * [1, 1, 0.1, 1]).astype(np.float32),
            _boundary_states(tree, rng),
        ]
    )
    reference = tree.tree_.predict(trees.project_states(tree, states))  # sklearn's own walk
    expected = tree.classes_[np.argmax(reference, axis=1)]
    np.testing.assert_array_equal(tree.predict(states), expected)
    np.testing.assert_array_equal(trees.predict(arrays, states), expected)
    return states, expected


@pytest.mark.parametrize("depth", [1, 2, 3])
def test_compiled_oblique_tree_is_exactly_sklearn_on_the_projected_features(data, depth):
    tree = trees.fit(data.states, data.actions, max_depth=depth, ccp_alpha=0.0, split="oblique")
    assert isinstance(tree, trees.ObliqueTreeClassifier) and trees.is_oblique(tree)
    arrays = trees.compile_tree(tree)
    assert arrays.n_features == 4 and trees.is_oblique(arrays)
    # at most two features per direction; the first four are the features themselves
    assert np.all((np.asarray(arrays.proj_weight) != 0).sum(axis=1) <= 2)
    np.testing.assert_array_equal(np.asarray(arrays.proj_weight)[:4, 0], np.ones(4))
    assert np.any((np.asarray(arrays.proj_weight) != 0).sum(axis=1) == 2)
    _, expected = _exactly_sklearn(tree, arrays, np.random.default_rng(depth))
    # both sides of the boundary occur, so the comparison decides something
    assert len(set(expected.tolist())) == 2


@pytest.mark.parametrize("depth", [1, 2, 3])
def test_compiled_node_oblique_tree_is_exactly_sklearn_and_prints_its_weights(data, depth):
    tree = trees.fit(
        data.states, data.actions, max_depth=depth, ccp_alpha=0.0, split="oblique-node"
    )
    assert isinstance(tree, trees.ObliqueTreeClassifier)
    arrays = trees.compile_tree(tree)
    feature, weight = np.asarray(arrays.proj_feature), np.asarray(arrays.proj_weight)
    # the identity, then blocks of 8 (one per split position and pass) weighing every feature
    assert feature.shape == weight.shape == (4 + 8 * (1 + 2 * (2**depth - 2)), 4)
    np.testing.assert_array_equal(feature[4:], np.tile(np.arange(4), (len(feature) - 4, 1)))
    used = np.asarray(arrays.feature)[np.asarray(arrays.is_split)]
    assert np.any((weight[used] != 0).sum(axis=1) == 4)  # a split on all four features
    states, expected = _exactly_sklearn(tree, arrays, np.random.default_rng(depth))
    assert len(set(expected.tolist())) == 2
    # each split's text carries the very float32 weights the walk computes with
    names = trees.split_feature_names(arrays, NAMES)
    for direction in used:
        printed = {}  # "0.34 cart position - 0.062 pole angle + ...": name -> signed weight
        for term in re.split(r" (?=[+-] )", names[direction]):
            sign, magnitude = (term[0], term[2:]) if term[:2] in ("+ ", "- ") else ("+", term)
            w, name = magnitude.split(" ", 1)
            printed[name] = float(w) * (-1 if sign == "-" else 1)
        row = zip(feature[direction], weight[direction], strict=True)
        computed = {NAMES[int(f)]: w for f, w in row if w != 0}
        assert printed.keys() == computed.keys(), names[direction]
        assert all(np.float32(printed[n]) == w for n, w in computed.items()), names[direction]
    again = trees.tree_from_json(json.loads(json.dumps(trees.tree_to_json(tree))))
    np.testing.assert_array_equal(again.predict(states), expected)


def test_node_oblique_splits_find_each_childs_own_direction():
    # left of x0 = 0 the action turns on x1 + x2, right of it on x1 - x2: no one set of
    # directions for the whole data set holds both, each child's own discriminant does
    rng = np.random.default_rng(0)
    x = rng.normal(size=(2000, 3)).astype(np.float32)
    a = np.where(x[:, 0] <= 0, (x[:, 1] + x[:, 2] > 0).astype(int), 2 + (x[:, 1] - x[:, 2] > 0))
    accuracy = {
        (split, k): float(
            np.mean(
                trees.fit(
                    x, a, max_depth=2, ccp_alpha=0.0, split=split, max_features_per_split=k
                ).predict(x)
                == a
            )
        )
        for split, k in (("axis", 2), ("oblique", 2), ("oblique", 3), ("oblique-node", 2))
    }
    assert accuracy[("oblique-node", 2)] > 0.985, accuracy
    assert max(v for key, v in accuracy.items() if key[0] != "oblique-node") < 0.9, accuracy
    # the children split on their own blocks (the root's block is rows 3 to 8), ~ x1 + x2 and
    # x2 - x1 (the weights scaled to unit length)
    tree = trees.fit(x, a, max_depth=2, ccp_alpha=0.0, split="oblique-node")
    arrays = trees.compile_tree(tree)
    assert np.all(np.asarray(arrays.feature)[1:] >= 9) and np.all(arrays.is_split)
    rules = trees.rules(tree, ["a", "b", "c"])
    assert re.search(r"if 0\.\d+ a \+ 0\.7\d* b \+ 0\.6\d* c <= ", rules), rules
    assert re.search(r"if -0\.\d+ a - 0\.6\d* b \+ 0\.7\d* c <= ", rules), rules
    # refits on other data keep the shapes (one compiled walk for every round)
    small = trees.fit(x[:40], a[:40], max_depth=2, split="oblique-node")
    big = trees.fit(x, a, max_depth=2, split="oblique-node")
    assert small.projection_weight_.shape == big.projection_weight_.shape == (3 + 6 * 5, 3)


def test_node_directions_give_a_feature_constant_where_they_were_computed_no_weight():
    # x2 is a contact, 1 exactly where the action is 2: the discriminant of actions 0 and 1
    # (on their states, where x2 is 0) has round-off there, which a rule would print
    rng = np.random.default_rng(2)
    x = rng.normal(size=(900, 3)).astype(np.float32)
    a = np.repeat([0, 1, 2], 300)
    x[:, 0] += a
    x[:, 2] = a == 2
    feature, weight = trees.node_directions(x, a, max_depth=1)
    assert feature.shape == weight.shape == (3 + 6, 3)
    magnitude = np.abs(weight[3:])
    assert np.all((magnitude == 0) | (magnitude >= 1e-5 * magnitude.max(axis=1, keepdims=True)))
    assert [0.0, 0.0, 1.0] in weight.tolist()  # x2 alone: action 2 against the others
    assert any(r[2] == 0 and r[0] != 0 != r[1] for r in weight[3:].tolist())  # 0 against 1


def test_node_oblique_regression_trees_and_bad_requests():
    rng = np.random.default_rng(1)
    x = rng.normal(size=(3000, 3)).astype(np.float32)
    torque = np.where(0.8 * x[:, 0] + 0.6 * x[:, 2] > 0.1, 2.0, -2.0)[:, None]
    tree = trees.fit(x, torque, max_depth=2, ccp_alpha=0, kind="regressor", split="oblique-node")
    assert isinstance(tree, trees.ObliqueTreeRegressor)
    assert tree.projection_weight_.shape == (3 + 1 * 5, 3)  # one least-squares row a block
    assert np.mean((tree.predict(x) - torque[:, 0]) ** 2) < 0.1
    arrays = trees.compile_tree(tree)
    states = np.concatenate([x, rng.normal(size=(3000, 3)).astype(np.float32) * 0.2])
    expected = tree.predict(states).astype(np.float32)
    np.testing.assert_array_equal(np.asarray(trees.predict(arrays, states)).reshape(-1), expected)
    with pytest.raises(GailjaxError, match="oblique-node"):
        trees.fit(x, torque, max_depth=6, kind="regressor", split="oblique-node")
    with pytest.raises(GailjaxError, match="oblique-node"):  # the message lists the choices
        trees.fit(x, torque, max_depth=2, kind="regressor", split="node")
    # every extractor's config takes it (the CLI's --split reads the same choices)
    assert gj.DAggerConfig(split="oblique-node").split == "oblique-node"
    with pytest.raises(GailjaxError, match="oblique-node"):
        gj.DAggerConfig(split="node")


def test_a_split_prints_its_weighted_sum_with_the_weights_it_computes_with(data):
    tree = trees.fit(data.states, data.actions, max_depth=1, split="oblique")
    arrays = trees.compile_tree(tree)
    text = trees.rules(arrays, NAMES, ("push left", "push right"))
    first = text.splitlines()[0]
    match = re.fullmatch(r"if (-?[\d.]+) ([a-z ]+?) ([+-]) ([\d.]+) ([a-z ]+) <= (\S+):", first)
    assert match, first  # e.g. "if 0.91 pole angle + 0.41 pole angular velocity <= 0.016:"
    w1, name1, sign, w2, name2, t = match.groups()
    d = int(arrays.feature[0])
    feature, weight = np.asarray(arrays.proj_feature)[d], np.asarray(arrays.proj_weight)[d]
    assert [name1, name2] == [NAMES[int(f)] for f in feature]
    printed = [float(w1), float(w2) * (-1 if sign == "-" else 1)]
    np.testing.assert_array_equal(np.float32(printed), weight)  # the very float32 weights
    assert float(t) == pytest.approx(float(arrays.threshold[0]), rel=1e-3)
    # the estimator prints the same, and so does the JSON round trip
    assert trees.rules(tree, NAMES, ("push left", "push right")) == text
    again = trees.tree_from_json(json.loads(json.dumps(trees.tree_to_json(tree))))
    assert isinstance(again, trees.ObliqueTreeClassifier)
    assert trees.rules(again, NAMES, ("push left", "push right")) == text
    states = np.random.default_rng(0).normal(size=(3000, 4)).astype(np.float32) * 0.2
    np.testing.assert_array_equal(again.predict(states), tree.predict(states))
    np.testing.assert_array_equal(
        pickle.loads(pickle.dumps(tree)).predict(states), tree.predict(states)
    )


def test_refits_keep_the_shapes_and_bad_requests_are_refused(data):
    a = trees.compile_tree(trees.fit(data.states, data.actions, max_depth=2, split="oblique"))
    b = trees.compile_tree(
        trees.fit(data.states[:50], data.actions[:50], max_depth=2, split="oblique")
    )
    assert a.proj_weight.shape == b.proj_weight.shape == (4 + 6, 2)
    with pytest.raises(GailjaxError, match="split"):
        trees.fit(data.states, data.actions, max_depth=2, split="diagonal")
    with pytest.raises(GailjaxError, match="max_features_per_split"):
        trees.fit(data.states, data.actions, max_depth=2, split="oblique", max_features_per_split=5)
    damaged = trees.tree_to_json(trees.fit(data.states, data.actions, max_depth=1, split="oblique"))
    damaged["projection"]["feature"][5] = [0, 9]
    with pytest.raises(GailjaxError, match="projection"):
        trees.tree_from_json(damaged)


@pytest.mark.slow  # two extractions and two compiled tree rollouts, about 15 s on 2 cores
def test_an_oblique_depth_1_tree_balances_where_an_axis_one_cannot(expert):
    axis = behavioural_cloning(ENV, expert, depth=1, n_expert_episodes=10, seed=0)
    oblique = behavioural_cloning(
        ENV, expert, depth=1, n_expert_episodes=10, seed=0, split="oblique"
    )
    assert oblique.config["split"] == "oblique" and axis.config["split"] == "axis"
    key = gj.protocol.algorithm_keys(0).selection
    axis_return = float(rollout.rollout(ENV, axis.policy, key, 30).returns.mean())
    oblique_return = float(rollout.rollout(ENV, oblique.policy, key, 30).returns.mean())
    assert axis_return < 250 < 400 < oblique_return


def test_turned_weights_are_written_back_and_other_features_refused(data):
    tree = trees.fit(data.states, data.actions, max_depth=1, split="oblique")
    arrays = trees.compile_tree(tree)
    d = int(arrays.feature[0])
    turned = arrays.replace(proj_weight=arrays.proj_weight.at[d].multiply(np.float32(-1.5)))
    rebuilt = trees.with_parameters(tree, turned)
    np.testing.assert_array_equal(trees.compile_tree(rebuilt).proj_weight, turned.proj_weight)
    states = np.random.default_rng(3).normal(size=(4000, 4)).astype(np.float32) * 0.2
    np.testing.assert_array_equal(rebuilt.predict(states), trees.predict(turned, states))
    assert not np.array_equal(rebuilt.predict(states), tree.predict(states))
    moved = arrays.replace(proj_feature=(arrays.proj_feature + 1) % 4)
    with pytest.raises(GailjaxError, match="features"):
        trees.with_parameters(tree, moved)


@pytest.mark.slow  # compiles the search for oblique trees (about 30 s on 2 cores)
def test_refining_an_oblique_tree_keeps_what_each_split_reads(expert):
    ex = behavioural_cloning(ENV, expert, depth=2, n_expert_episodes=2, seed=0, split="oblique")
    small = dict(population=8, generations=4, episodes=4, selection_episodes=20)
    result = refinement.refine(ENV, ex, expert, seed=0, weights=True, n_eval_episodes=20, **small)
    before, after = ex.arrays, result.arrays
    for field in ("feature", "is_split", "proj_feature"):
        np.testing.assert_array_equal(getattr(before, field), getattr(after, field))
    assert np.all((np.asarray(after.proj_weight) != 0) == (np.asarray(before.proj_weight) != 0))
    assert result.config["rotated_directions"]  # a real oblique split was there to turn
    assert isinstance(result.tree, trees.ObliqueTreeClassifier)
    states = np.random.default_rng(2).normal(size=(5000, 4)).astype(np.float32) * 0.3
    np.testing.assert_array_equal(result.tree.predict(states), trees.predict(after, states))
    np.testing.assert_array_equal(trees.compile_tree(result.tree).proj_weight, after.proj_weight)
    axis = behavioural_cloning(ENV, expert, depth=1, n_expert_episodes=2, seed=0)
    with pytest.raises(GailjaxError, match="weights"):
        refinement.refine(ENV, axis, expert, seed=0, weights=True)


def test_report_leaves_walk_and_name_oblique_splits(data):
    tree = trees.fit(data.states, data.actions, max_depth=2, ccp_alpha=0.0, split="oblique")
    arrays = trees.compile_tree(tree)
    states = np.random.default_rng(4).normal(size=(5000, 4)).astype(np.float32) * 0.2
    reached = trees.leaf_indices(arrays, states)
    np.testing.assert_array_equal(
        np.asarray(arrays.leaf_action)[reached], trees.predict(arrays, states)
    )
    names = trees.split_feature_names(arrays, NAMES)
    conditions = [c for leaf in trees.leaves(arrays, NAMES) for c in leaf.conditions]
    used = {names[int(f)] for f in np.asarray(arrays.feature)[np.asarray(arrays.is_split)]}
    assert any(" + " in n or " - " in n for n in used)  # an oblique split among them
    assert all(any(c.startswith(n + " ") for n in used) for c in conditions)


def test_an_unturned_direction_is_exactly_the_fitted_one(data):
    # the search's starting point (angle 0) must be the extracted tree itself, bit for bit:
    # re-normalising and re-rounding the weights would change it (0.9, 0.45 -> 0.89, 0.45)
    tree = trees.fit(data.states, data.actions, max_depth=3, ccp_alpha=0.0, split="oblique")
    base = trees.compile_tree(tree)
    layout = trees.heap_layout(tree)
    used = np.unique(np.asarray(base.feature)[layout.split_heap])
    two = (np.asarray(base.proj_weight) != 0).sum(axis=1) == 2
    rotated = used[two[used]]
    # weights as the fitter may round them: not of unit length (Acrobot's 0.9, -0.45)
    weight = np.asarray(base.proj_weight).copy()
    weight[rotated[0]] = np.float32([0.9, -0.45])
    base = base.replace(proj_weight=jnp.asarray(weight))
    states = np.asarray(data.states, np.float64)
    space = refinement._Space(
        base=base,
        split_heap=layout.split_heap,
        step=np.ones(len(layout.split_heap), np.float32),
        leaf_owner=layout.leaf_owner,
        n_leaves=len(layout.leaf_node),
        action_space=gj.Discrete(2),
        leaves=True,
        rotated=rotated,
        mean=states.mean(axis=0),
        cov=np.cov(states, rowvar=False),
    )
    assert space.n_angles >= 1
    start = space.start()
    turned = start.copy()
    turned[len(layout.split_heap)] = 0.2  # the first rotated direction, 0.2 rad
    stacked = space.stack(np.stack([start, turned]))
    for field in ("threshold", "proj_weight", "leaf_action", "feature", "proj_feature"):
        np.testing.assert_array_equal(np.asarray(getattr(stacked, field))[0], getattr(base, field))
    direction = int(space.rotated[0])
    assert not np.array_equal(
        np.asarray(stacked.proj_weight)[1, direction], np.asarray(base.proj_weight)[direction]
    )


def test_an_oblique_tree_is_refused_by_the_code_export(data):
    from gailjax import export

    tree = trees.fit(data.states, data.actions, max_depth=1, split="oblique")
    with pytest.raises(GailjaxError, match="oblique tree .* cannot be exported"):
        export.to_python(tree)


def test_gail_takes_split_oblique_from_the_start_and_on_the_command_line(tmp_path, capsys):
    from gailjax import cli
    from gailjax.algorithms.gail import gail_group

    with pytest.raises(GailjaxError, match="must share 'split'"):  # one projection per group
        gail_group(ENV, None, [(gj.GAILConfig(), 0), (gj.GAILConfig(split="oblique"), 1)])
    out = tmp_path / "gail"
    # depth 2, unpruned: the depth-1 refit split into two leaves of one action, which every
    # fit now merges (a split that changes nothing), leaving no rule to print
    argv = ["extract", "--algo", "gail", "--split", "oblique", "--depth", "2", "--epochs", "1"]
    argv += ["--ccp-alpha", "0"]
    tiny = ["--disc-steps", "10", "--selection-episodes", "2", "--n-eval-episodes", "2"]
    assert cli.main([*argv, *tiny, "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert re.search(r"if -?\d\.\d+ [a-z ]+ [+-] \d\.\d+ [a-z ]+ <= ", text)  # a weighted sum
    results = json.loads((out / "results.json").read_text())
    assert results["config"]["split"] == "oblique"
    # the starting tree (two reset states) and the refit are both oblique: they stack
    tree = gj.job.read_tree(out)
    assert trees.is_oblique(tree) and trees.compile_tree(tree).proj_weight.shape == (10, 2)


def test_an_oblique_regression_tree_finds_a_slanted_switching_line_exactly():
    # continuous actions switching on a slanted line (as Pendulum's near bang-bang expert)
    rng = np.random.default_rng(0)
    x = rng.normal(size=(3000, 3)).astype(np.float32)
    torque = np.where(0.8 * x[:, 0] + 0.6 * x[:, 2] > 0.1, 2.0, -2.0)[:, None]
    axis = trees.fit(x, torque, max_depth=1, ccp_alpha=0, kind="regressor")
    oblique = trees.fit(x, torque, max_depth=1, ccp_alpha=0, kind="regressor", split="oblique")
    assert isinstance(oblique, trees.ObliqueTreeRegressor) and trees.is_oblique(oblique)
    error = {t: float(np.mean((t.predict(x) - torque[:, 0]) ** 2)) for t in (axis, oblique)}
    assert error[oblique] < 0.1 * error[axis]  # the least-squares direction is the line's
    rules = trees.rules(oblique, ["a", "b", "c"], ["torque"])
    assert re.match(r"if 0\.8\d? a \+ 0\.[56]\d? c <= 0\.\d+:", rules), rules  # ~(0.8, 0.6)
    # exact against scikit-learn on the projected features, at and beside the threshold
    arrays = trees.compile_tree(oblique)
    d, t = int(arrays.feature[0]), float(arrays.threshold[0])
    (fa, fb), (wa, wb) = np.asarray(arrays.proj_feature)[d], np.asarray(arrays.proj_weight)[d]
    edge = rng.normal(size=(4000, 3)).astype(np.float32)
    edge[:, fb] = ((t - float(wa) * edge[:, fa].astype(np.float64)) / float(wb)).astype(np.float32)
    steps = rng.integers(-3, 4, size=4000)
    for _ in range(3):
        edge[steps > 0, fb] = np.nextafter(edge[steps > 0, fb], np.float32(np.inf))
        edge[steps < 0, fb] = np.nextafter(edge[steps < 0, fb], np.float32(-np.inf))
        steps = steps - np.sign(steps)
    states = np.concatenate([x, edge])
    expected = oblique.predict(states).astype(np.float32)
    np.testing.assert_array_equal(np.asarray(trees.predict(arrays, states)).reshape(-1), expected)
    assert len(np.unique(expected[3000:])) == 2  # both sides of the line are reached
    back = trees.tree_from_json(json.loads(json.dumps(trees.tree_to_json(oblique))))
    assert isinstance(back, trees.ObliqueTreeRegressor)
    np.testing.assert_array_equal(back.predict(states), oblique.predict(states))
