"""gailjax.export: the tree as Python, C and JSON decides exactly as scikit-learn; the tree back
in a plain gymnasium loop returns what gailjax's own evaluation says."""

import json
import re
import shutil
import subprocess
from pathlib import Path

import gymnasium
import numpy as np
import pytest
from test_trees import _edge_states, _sklearn_predict, _trees_for

import gailjax as gj
from gailjax import cli, export, policies, rollout, trees
from gailjax.errors import GailjaxError

SB3_DQN = Path(__file__).parent / "data" / "sb3" / "dqn_cartpole.zip"


def _python_policy(source: str, name: str = "policy"):
    namespace: dict = {}
    exec(compile(source, "<exported>", "exec"), namespace)
    return namespace[name]


def test_python_threshold_is_exact_for_every_float64_around_it():
    """x <= T iff float32(x) <= t32, at and beside the rounding midpoints where it can fail."""
    rng = np.random.default_rng(0)
    max32 = np.finfo(np.float32).max
    t32s = [0.0, -0.0, 1e-45, -1e-45, 1.0, -1.0, max32, -max32, 1.1754944e-38, 1000.0]
    t32s += list(rng.normal(size=300).astype(np.float32))
    t32s += list((rng.normal(size=100) * 1e30).astype(np.float32))
    for t in np.asarray(t32s, np.float32):
        big = float(export.python_threshold(t))
        with np.errstate(over="ignore"):
            up, down = np.nextafter(t, np.float32(np.inf)), np.nextafter(t, np.float32(-np.inf))
        mid_up = float(t) / 2 + float(up) / 2 if np.isfinite(up) else float(t) * (1 + 2**-25)
        mid_down = float(t) / 2 + float(down) / 2 if np.isfinite(down) else -big
        xs = [float(t), float(down), mid_up, mid_down, big]
        for x in list(xs):
            xs += [np.nextafter(x, np.inf), np.nextafter(x, -np.inf)]
        if np.isfinite(up):
            xs.append(float(up))
        xs += [np.inf, -np.inf, 1e300, -1e300]
        for x in xs:
            with np.errstate(over="ignore"):
                expected = bool(np.float32(x) <= t)
            assert (x <= big) == expected, (t, x, big)


def test_python_export_equals_sklearn_on_float32_edge_cases():
    for obs_dim in (2, 4, 6):
        rng = np.random.default_rng(obs_dim)
        for tree in _trees_for(obs_dim, rng):
            states = _edge_states(tree, obs_dim, rng)
            policy = _python_policy(export.to_python(tree))
            got = np.array([policy(list(map(float, row))) for row in states])
            np.testing.assert_array_equal(got, _sklearn_predict(tree, states))


def test_python_export_casts_float64_input_like_sklearn():
    """float64 input between float32 values or past float32's range: as sklearn's cast."""
    rng = np.random.default_rng(7)
    tree = _trees_for(3, rng)[6]  # depth 5
    t = tree.tree_
    splits = np.flatnonzero(t.children_left != -1)
    rows = []
    for node in splits:
        t64 = t.threshold[node]
        for x in (t64, np.nextafter(t64, np.inf), np.nextafter(t64, -np.inf), 1e300, -1e39):
            row = rng.normal(size=3)
            row[t.feature[node]] = x
            rows.append(row)
    states = np.array(rows)
    policy = _python_policy(export.to_python(tree))
    with np.errstate(over="ignore"):
        expected = _sklearn_predict(tree, states.astype(np.float32))
    np.testing.assert_array_equal([policy(list(row)) for row in states], expected)
    np.testing.assert_array_equal(trees.predict(tree, states), expected)


def test_python_export_reads_well_and_refuses_nan():
    spec = gj.make("CartPole-v1")
    data = rollout.to_dataset(rollout.rollout(spec, policies.controller(spec.name), 0, 3))
    tree = trees.fit(data.states, data.actions, max_depth=2)
    source = export.to_python(tree, spec.feature_names, spec.action_names, env_name=spec.name)
    assert not re.search(r"^\s*(import|from) ", source, flags=re.M)  # dependency-free
    assert "# pole angle <=" in source or "# pole angular velocity <=" in source
    assert "return 1  # push right" in source
    policy = _python_policy(source)
    with pytest.raises(ValueError, match="NaN"):
        policy([float("nan")] * 4)
    with pytest.raises(ValueError, match="expected 4 numbers"):
        policy([0.0] * 3)


def _c_program(functions: list[str], n_features: int) -> str:
    calls = "\n".join(
        f'        if (which == {i}) printf("%d\\n", policy_{i}(row));'
        for i in range(len(functions))
    )
    return f"""#include <stdio.h>
{chr(10).join(f"int policy_{i}(const float *obs);" for i in range(len(functions)))}
int main(int argc, char **argv)
{{
    float row[{n_features}];
    int which;
    FILE *f = fopen(argv[1], "rb");
    (void)argc;
    while (fread(&which, sizeof which, 1, f) == 1 && fread(row, sizeof row, 1, f) == 1) {{
{calls}
    }}
    return 0;
}}
"""


@pytest.mark.skipif(shutil.which("cc") is None, reason="no C compiler (cc) on this machine")
def test_c_export_compiles_cleanly_and_equals_sklearn_on_edge_cases(tmp_path):
    for obs_dim in (2, 4, 6):
        rng = np.random.default_rng(obs_dim)
        fitted = _trees_for(obs_dim, rng)
        sources, records, expected = [], [], []
        for i, tree in enumerate(fitted):
            sources.append(export.to_c(tree, function_name=f"policy_{i}"))
            states = _edge_states(tree, obs_dim, rng)
            for row in states:
                records.append(np.int32(i).tobytes() + row.astype("<f4").tobytes())
            expected.append(_sklearn_predict(tree, states))
        for i, source in enumerate(sources):
            path = tmp_path / f"policy_{i}.c"
            path.write_text(source)
            # the promise: it compiles with every warning as an error
            subprocess.run(
                ["cc", "-std=c99", "-c", "-Wall", "-Werror", str(path), "-o", str(path) + ".o"],
                check=True,
                capture_output=True,
            )
        main = tmp_path / "main.c"
        main.write_text(_c_program(sources, obs_dim))
        binary = tmp_path / f"run{obs_dim}"
        objects = [str(tmp_path / f"policy_{i}.c.o") for i in range(len(sources))]
        subprocess.run(["cc", "-std=c99", str(main), *objects, "-o", str(binary)], check=True)
        rows = tmp_path / "rows.bin"
        rows.write_bytes(b"".join(records))
        out = subprocess.run([str(binary), str(rows)], check=True, capture_output=True, text=True)
        np.testing.assert_array_equal(np.array(out.stdout.split(), int), np.concatenate(expected))


def test_c_literals_are_exact():
    for value in (0.1, -2.5, 1e-45, 3.4028235e38, 0.0, 1.1754942e-38):
        literal = export.c_float_literal(np.float32(value))
        assert literal.endswith("f")
        assert np.float32(float.fromhex(literal[:-1])) == np.float32(value)


def test_json_loads_back_bit_for_bit_and_rejects_damage():
    rng = np.random.default_rng(3)
    for tree in _trees_for(4, rng):
        arrays = trees.compile_tree(tree)
        data = json.loads(json.dumps(export.to_json(tree, env_name="x")))
        back = export.tree_arrays_from_json(data)
        for field in ("feature", "is_split", "leaf_action"):
            np.testing.assert_array_equal(getattr(back, field), getattr(arrays, field))
        np.testing.assert_array_equal(
            np.asarray(back.threshold).view(np.uint32), np.asarray(arrays.threshold).view(np.uint32)
        )
        assert back.n_features == arrays.n_features and back.max_depth == arrays.max_depth
        assert data["n_leaves"] == arrays.n_leaves
    root = data["tree"]
    assert set(root) in (
        {"action", "action_name"},
        {"feature", "feature_name", "threshold", "left", "right"},
    )
    data["threshold"][0] = 0.1  # not a float32 value
    with pytest.raises(
        GailjaxError, match="src: not a gailjax exported tree .thresholds must be finite float32"
    ):
        export.tree_arrays_from_json(data, "src")
    data["threshold"] = data["threshold"][:-1]
    with pytest.raises(GailjaxError, match="shapes of a depth-8 tree"):
        export.tree_arrays_from_json(data, "src")


def test_gymnasium_policy_walks_like_predict():
    rng = np.random.default_rng(4)
    for tree in _trees_for(4, rng):
        policy = gj.to_gymnasium_policy(tree)
        states = _edge_states(tree, 4, rng)
        np.testing.assert_array_equal([policy(s) for s in states], _sklearn_predict(tree, states))
    with pytest.raises(ValueError, match=r"expected shape \(4,\)"):
        policy(np.zeros(3))


# 100 episodes a side in the default run (~18k gymnasium steps, each a call of the policy);
# 300 with -m slow, for a 1.7x narrower interval
@pytest.mark.parametrize("n", [100, pytest.param(300, marks=pytest.mark.slow)])
def test_tree_replayed_in_gymnasium_returns_what_gailjax_measures(n):
    """A depth-1 tree in gymnasium's own CartPole (float64 physics) against gailjax's evaluation
    in gymnax (float32): the mean returns agree within their 99.9% interval."""
    spec = gj.make("CartPole-v1")
    data = rollout.to_dataset(rollout.rollout(spec, policies.controller(spec.name), 1, 5))
    tree = trees.fit(data.states, data.actions, max_depth=1, ccp_alpha=0.0)
    ours = np.asarray(rollout.rollout(spec, trees.as_policy(tree), 2, n).returns)
    policy = gj.to_gymnasium_policy(tree)
    env = gymnasium.make("CartPole-v1")
    theirs = []
    for episode in range(n):
        obs, _ = env.reset(seed=episode)
        total, done = 0.0, False
        while not done:
            obs, reward, terminated, truncated, _ = env.step(policy(obs))
            total += reward
            done = terminated or truncated
        theirs.append(total)
    theirs = np.asarray(theirs)
    assert ours.std() > 1 and theirs.std() > 1  # returns that vary: the comparison means something
    standard_error = np.sqrt(ours.var(ddof=1) / n + theirs.var(ddof=1) / n)
    assert abs(ours.mean() - theirs.mean()) < 3.3 * standard_error, (ours.mean(), theirs.mean())


def test_extract_an_sb3_model_then_export_it(tmp_path, capsys):
    """The README's two commands: extract from an SB3 zip, then export the tree three ways."""
    out = tmp_path / "run"
    argv = ["extract", "--expert", f"sb3:{SB3_DQN}", "--env", "CartPole-v1", "--depth", "2"]
    argv += ["--n-expert-episodes", "2", "--n-eval-episodes", "4", "--out", str(out)]
    assert cli.main(argv) == 0
    results = json.loads((out / "results.json").read_text())
    assert results["expert"]["spec"] == f"sb3:{SB3_DQN}"
    assert "SB3 DQN expert" in results["expert"]["name"]
    tree = trees.tree_from_json(json.loads((out / "tree.json").read_text()))
    states = np.random.default_rng(0).normal(size=(500, 4)).astype(np.float32) * 0.3
    for fmt in ("python", "c", "json"):
        assert cli.main(["export", str(out), "--format", fmt]) == 0
    policy = _python_policy((out / "policy.py").read_text())
    np.testing.assert_array_equal([policy(list(s)) for s in states], tree.predict(states))
    assert "int policy(const float *obs)" in (out / "policy.c").read_text()
    exported = json.loads((out / "policy.json").read_text())
    assert exported["env"] == "CartPole-v1" and exported["action_names"] == [
        "push left",
        "push right",
    ]
    np.testing.assert_array_equal(
        trees.predict(export.tree_arrays_from_json(exported), states), tree.predict(states)
    )
    replay = gj.to_gymnasium_policy(out)
    assert [replay(s) for s in states[:50]] == list(tree.predict(states[:50]))
    assert replay.feature_names[2] == "pole angle"
    from_json = gj.to_gymnasium_policy(out / "policy.json")
    assert [from_json(s) for s in states[:50]] == list(tree.predict(states[:50]))
    assert cli.main(["export", str(tmp_path / "nothing")]) == 2
    assert "no such folder or file" in capsys.readouterr().err
