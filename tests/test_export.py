"""gailjax.export: the tree as Python, C and JSON decides exactly as scikit-learn; the tree back
in a plain gymnasium loop returns what gailjax's own evaluation says."""

import ast
import io
import json
import re
import shutil
import subprocess
import tokenize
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
        assert data["arrays"]["n_leaves"] == arrays.n_leaves
    root = data["tree"]
    assert set(root) in (
        {"action", "action_name"},
        {"feature", "feature_name", "threshold", "left", "right"},
    )
    data["arrays"]["threshold"][0] = 0.1  # not a float32 value
    with pytest.raises(
        GailjaxError, match="src: not a gailjax tree file .thresholds must be finite float32"
    ):
        export.tree_arrays_from_json(data, "src")
    data["arrays"]["threshold"] = data["arrays"]["threshold"][:-1]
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
    """The SB3 page's two commands (docs/guide/sb3.md): extract from an SB3 zip, then export the tree three ways."""
    out = tmp_path / "run"
    argv = ["extract", "--algo", "bc", "--expert", f"sb3:{SB3_DQN}", "--env", "CartPole-v1"]
    argv += ["--depth", "2"]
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


# --- issue 34: names from a shared results folder are data, never code ---------------------------

X4 = np.random.default_rng(11).normal(size=(300, 4)).astype(np.float32)
SMALL_TREE = trees.fit(X4, (X4[:, 0] + X4[:, 2] > 0).astype(int) + (X4[:, 1] > 1), max_depth=3)
PLAIN = (["a", "b", "c", "d"], ["l", "m", "r"])


def _results_folder(folder: Path, env, feature_names, action_names) -> Path:
    folder.mkdir()
    (folder / "tree.json").write_text(json.dumps(trees.tree_to_json(SMALL_TREE)))
    results = {"env": env, "feature_names": feature_names, "action_names": action_names}
    (folder / "results.json").write_text(json.dumps(results))
    return folder


def _hostile(marker: Path) -> list[str]:
    """Names that end a docstring, a comment or a string and run code (each writes marker)."""
    run = f'open({str(marker)!r}, "w").close()'
    return [
        f'x"""\n{run}\n"""',
        f'x""";{run};"""',
        f"x'''\n{run}\n'''",
        f"x\r{run}\r",
        f"x\\\n{run}",
        f"x\n{run}  # \x00\u2028\u0085\ud800",
        'x */\n#include "/etc/hostname"\nint injected(void) { return 1; } /*',
        "x */ int injected2(void) { return 2; } /* ??/",
        "\u202e\ufeffx\x1b[2J\\N{",
    ]


def _python_shape(source: str, name: str = "policy") -> str:
    """The module with its docstring and name data blanked: what runs."""
    module = ast.parse(source)
    docstring, features, actions, function = module.body
    assert isinstance(docstring.value, ast.Constant) and isinstance(docstring.value.value, str)
    assert [t.id for t in features.targets] == ["FEATURE_NAMES"]
    assert [t.id for t in actions.targets] == ["ACTION_NAMES"]
    assert isinstance(function, ast.FunctionDef) and function.name == name
    for node in (features, actions):
        assert all(isinstance(e, ast.Constant) for e in node.value.elts)
        node.value = ast.Constant(None)
    return ast.dump(ast.Module(body=[function], type_ignores=[]))


def test_python_export_of_hostile_names_runs_no_code(tmp_path, capsys):
    """Issue 34 item 1: names with quotes, newlines, NUL, surrogates... become data."""
    marker = tmp_path / "ran"
    hostile = _hostile(marker)
    plain_source = export.to_python(SMALL_TREE, *PLAIN)
    # the env name alone went into the docstring as it was: `import policy` ran it
    folder = _results_folder(tmp_path / "env-only", hostile[0], *PLAIN)
    assert cli.main(["export", str(folder), "--format", "python"]) == 0, capsys.readouterr()
    exec(compile((folder / "policy.py").read_text(), "policy.py", "exec"), {})
    assert not marker.exists()
    for i, name in enumerate(hostile):
        features, actions = [name, f"{name}1", "c", "d"], ["l", name, f"r{name}"]
        folder = _results_folder(tmp_path / f"run{i}", name, features, actions)
        assert cli.main(["export", str(folder), "--format", "python"]) == 0, capsys.readouterr()
        source = (folder / "policy.py").read_text(encoding="utf-8")
        # the same program as for plain names; the names kept exactly, as data
        assert _python_shape(source) == _python_shape(plain_source)
        namespace: dict = {}
        exec(compile(source, "policy.py", "exec"), namespace)
        assert not marker.exists(), name
        assert set(namespace) == {"__builtins__", "__doc__", "FEATURE_NAMES", "ACTION_NAMES"} | {
            "policy"
        }
        assert namespace["FEATURE_NAMES"] == tuple(features)
        assert namespace["ACTION_NAMES"] == tuple(actions)
        policy = namespace["policy"]
        assert [policy(list(map(float, s))) for s in X4[:50]] == list(SMALL_TREE.predict(X4[:50]))
        # the docstring and comments say the names, sanitised: printable, on one line
        comments = [
            tok.string
            for tok in tokenize.generate_tokens(io.StringIO(source).readline)
            if tok.type == tokenize.COMMENT
        ]
        for text in [namespace["__doc__"], *comments]:
            assert all(ch.isprintable() or ch == "\n" for ch in text), repr(text)
            assert '"' not in text and "\\" not in text


def _c_code(source: str) -> str:
    """What a C compiler sees once comments are gone: the source has no string literals, and
    (checked by _c_lexes_plainly) no line splice or trigraph, so a regex finds its comments."""
    return re.sub(r"/\*.*?\*/", " ", source, flags=re.S)


def _c_lexes_plainly(source: str) -> bool:
    return source.isascii() and "\\" not in source and "??" not in source


def test_c_export_of_hostile_names_injects_no_code(tmp_path, capsys):
    """Issue 34 item 2: `*/`, newlines, `#include` in any name stay inside their comment."""
    hostile = _hostile(tmp_path / "ran")
    plain_code = _c_code(export.to_c(SMALL_TREE, *PLAIN))
    sources = []
    for i, name in enumerate(hostile):
        features, actions = [name, f"{name}1", "c", "d"], ["l", name, f"r{name}"]
        folder = _results_folder(tmp_path / f"run{i}", name, features, actions)
        assert cli.main(["export", str(folder), "--format", "c"]) == 0, capsys.readouterr()
        source = (folder / "policy.c").read_text()
        assert _c_code(source) == plain_code, name
        assert _c_lexes_plainly(source), name
        sources.append(source)
    if shutil.which("cc") is None:
        return
    for i, source in enumerate(sources[6:8]):  # the two that define functions today
        path = tmp_path / f"hostile{i}.c"
        path.write_text(source)
        subprocess.run(
            ["cc", "-std=c99", "-c", "-Wall", "-Werror", str(path), "-o", f"{path}.o"],
            check=True,
            capture_output=True,
        )
        if shutil.which("nm"):
            symbols = subprocess.run(
                ["nm", "--defined-only", f"{path}.o"], check=True, capture_output=True, text=True
            ).stdout.split()
            assert "policy" in symbols and not any("injected" in s for s in symbols)


@pytest.mark.parametrize(
    "fmt, name, why",
    [
        ("python", "class", "a Python keyword"),
        ("python", "None", "a Python keyword"),
        ("python", "len", "a name the module uses"),
        ("python", "float", "a name the module uses"),
        ("python", "FEATURE_NAMES", "a name the module uses"),
        ("python", "__doc__", "reserved"),
        ("c", "int", "a C keyword"),
        ("c", "return", "a C keyword"),
        ("c", "_Bool", "reserved"),
        ("c", "__LINE__", "reserved"),
        ("c", "main", "reserved"),
        ("c", "class", "a C\\+\\+ keyword"),
        ("python", "1a", "not a valid function name"),
        ("c", "x-y", "not a valid function name"),
        ("python", "", "not a valid function name"),
        ("c", "caf\u00e9", "not a valid function name"),
    ],
)
def test_export_refuses_a_function_name_the_language_reserves(tmp_path, capsys, fmt, name, why):
    """`--name class`/`None` gave a .py that does not import, `int` a .c that does not compile."""
    folder = _results_folder(tmp_path / "run", "env", *PLAIN)
    assert cli.main(["export", str(folder), "--format", fmt, "--name", name]) == 2
    err = capsys.readouterr().err
    assert re.search(rf"--name: {re.escape(repr(name))} is {why}", err), err
    assert len(err.strip().splitlines()) == 1
    assert not list(folder.glob("policy*"))
    writer = export.to_python if fmt == "python" else export.to_c
    with pytest.raises(GailjaxError, match="--name"):
        writer(SMALL_TREE, function_name=name)


@pytest.mark.skipif(shutil.which("cc") is None, reason="no C compiler (cc) on this machine")
def test_unusual_but_valid_function_names_import_and_compile(tmp_path):
    for name in ("match", "print", "obs", "x0", "_", "Policy_2"):
        namespace: dict = {}
        exec(export.to_python(SMALL_TREE, function_name=name), namespace)
        assert namespace[name](list(map(float, X4[0]))) == SMALL_TREE.predict(X4[:1])[0]
    for name in ("obs", "policy_", "_x", "float32", "x0"):
        path = tmp_path / f"{name}.c"
        path.write_text(export.to_c(SMALL_TREE, function_name=name))
        subprocess.run(
            ["cc", "-std=c99", "-c", "-Wall", "-Werror", str(path), "-o", f"{path}.o"],
            check=True,
            capture_output=True,
        )


def test_export_out_a_folder_is_refused_and_leaves_nothing(tmp_path, capsys):
    """Issue 34 item 10: `--out DIR` left a stray DIR.tmp behind."""
    folder = _results_folder(tmp_path / "run", "env", *PLAIN)
    target = tmp_path / "out"
    target.mkdir()
    assert cli.main(["export", str(folder), "--out", str(target)]) == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out", "run"]
    assert not list(target.iterdir())
    err = capsys.readouterr().err
    assert f"--out: {target} is a folder; give the file to write, e.g. {target}/policy.py" in err
    # and a name the file system cannot take is a one-line error, not ENAMETOOLONG's traceback
    too_long = tmp_path / ("x" * 300) / "policy.py"
    assert cli.main(["export", str(folder), "--out", str(too_long)]) == 2
    assert "--out: cannot write" in capsys.readouterr().err


# --- issue 34 item 7: a tree acts in its environment's actions, or is refused ---------------------

TWO_ACTIONS_LABELS = (X4[:, 0] > 0).astype(int)
TWO_ACTIONS = trees.fit(X4, TWO_ACTIONS_LABELS, max_depth=2)  # for CartPole-v1


def _tree_folder(folder: Path, tree_data: dict, results: dict | None) -> Path:
    folder.mkdir()
    (folder / "tree.json").write_text(json.dumps(tree_data))
    if results is not None:
        (folder / "results.json").write_text(json.dumps(results))
    return folder


def _one_line_error(capsys, *parts) -> str:
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1, err
    for part in parts:
        assert part in err, err
    return err


@pytest.mark.parametrize("classes", [[-1, 1], [0, 7]])
def test_a_tree_json_whose_classes_are_not_the_envs_actions_is_refused(tmp_path, capsys, classes):
    """Issue 34 item 7: classes [-1, 1] were exported as `return -1  # push right`, and a
    gymnasium policy of classes [0, 7] returned 7 to CartPole."""
    # a tree fitted on those classes (a file's arrays are its nodes' compiled form, so the
    # classes cannot be changed alone: tests/test_trees_io.py)
    data = trees.tree_to_json(trees.fit(X4, np.asarray(classes)[TWO_ACTIONS_LABELS], max_depth=2))
    folder = _tree_folder(tmp_path / "run", data, {"env": "CartPole-v1"})
    for fmt in ("python", "c", "json"):
        assert cli.main(["export", str(folder), "--format", fmt]) == 2
        _one_line_error(capsys, f"{folder / 'tree.json'}: classes", "CartPole-v1", "[0, 2)")
    assert not list(folder.glob("policy*"))
    with pytest.raises(GailjaxError, match="classes .* not all actions of CartPole-v1"):
        gj.to_gymnasium_policy(folder)
    # an environment gailjax does not know: the actions its names count
    named = _tree_folder(tmp_path / "named", data, {"env": "mine", "action_names": ["l", "r"]})
    with pytest.raises(GailjaxError, match="results.json's action_names"):
        gj.to_gymnasium_policy(named)
    # the fitted estimator itself
    labels = np.asarray(classes)[(X4[:, 0] > 0).astype(int)]
    fitted = trees.fit(X4, labels, max_depth=2)
    if classes[0] < 0:  # no environment at all: an action is still an index >= 0
        with pytest.raises(GailjaxError, match=r"classes \[-1, 1\]"):
            gj.to_gymnasium_policy(fitted)
        with pytest.raises(GailjaxError, match=r"classes \[-1, 1\]"):
            export.to_python(fitted)
        alone = tmp_path / "alone.json"
        alone.write_text(json.dumps(data))
        with pytest.raises(GailjaxError, match=r"alone.json: classes \[-1, 1\]"):
            gj.to_gymnasium_policy(alone)


def test_an_export_json_whose_leaf_actions_are_not_its_actions_is_refused(tmp_path, capsys):
    """Issue 34 item 7: an export JSON with leaf_action 99 became a policy that returned 99."""
    # the arrays alone (an estimator's arrays must be its nodes' compiled form)
    data = export.to_json(trees.compile_tree(SMALL_TREE), *PLAIN, env_name="mine")
    data["arrays"]["leaf_action"][0] = 99
    path = tmp_path / "policy.json"
    path.write_text(json.dumps(data))
    with pytest.raises(GailjaxError, match=r"policy.json: leaf actions \[0, 1, 2, 99\]"):
        gj.to_gymnasium_policy(path)
    with pytest.raises(GailjaxError, match="action_names"):
        export.tree_arrays_from_json(data, "src")
    assert cli.main(["export", str(path), "--format", "python", "--out", str(tmp_path / "p.py")])
    _one_line_error(
        capsys, f"{path}: leaf actions", "action_names (an action is an integer in [0, 3))"
    )
    # where it names an environment gailjax knows, its actions are that environment's
    data = export.to_json(
        trees.compile_tree(TWO_ACTIONS),
        PLAIN[0],
        ["push left", "push right"],
        env_name="CartPole-v1",
    )
    data["arrays"]["leaf_action"][0] = 2
    with pytest.raises(GailjaxError, match="src: leaf actions .* not all actions of CartPole-v1"):
        export.tree_arrays_from_json(data, "src")
    data = export.to_json(SMALL_TREE, *PLAIN, env_name="CartPole-v1")  # 3 actions
    with pytest.raises(GailjaxError, match="src: action_names: 3 names given but CartPole-v1"):
        export.tree_arrays_from_json(data, "src")


@pytest.mark.parametrize(
    "field, value, why",
    [
        ("feature_names", 5, "expected a list of names .strings., got int"),
        ("feature_names", "abcd", "expected a list of names .strings., got str 'abcd'"),
        ("action_names", "lmr", "expected a list of names .strings., got str 'lmr'"),
        ("action_names", ["l", 2, "r"], "names .strings., found int 2 in it"),
        ("env", ["CartPole-v1"], "env must be a name"),
    ],
)
def test_names_in_a_results_json_are_lists_of_strings(tmp_path, capsys, field, value, why):
    """Issue 34 item 9: `feature_names: 5` was a TypeError traceback, and "abcd" was split
    into four feature names, one a letter."""
    folder = _results_folder(tmp_path / "run", "mine", *PLAIN)
    results = json.loads((folder / "results.json").read_text())
    (folder / "results.json").write_text(json.dumps({**results, field: value}))
    assert cli.main(["export", str(folder)]) == 2
    err = _one_line_error(capsys, f"{folder / 'results.json'}: {field}")
    assert re.search(why, err), err
    with pytest.raises(GailjaxError, match=why):
        gj.to_gymnasium_policy(folder)
    if field != "env":
        with pytest.raises(GailjaxError, match=f"^{field}: expected a list of names"):
            export.to_python(SMALL_TREE, **{field: value})


def test_a_result_exports_as_its_tree_with_its_envs_names():
    result = gj.extract("CartPole-v1", "controller", gj.BCConfig(depth=2), n_eval_episodes=5)
    env, tree = result.env, result.extraction.tree
    names = (list(env.feature_names), list(env.action_names))
    assert export.to_python(result) == export.to_python(tree, *names, env_name=env.name)
    assert export.to_c(result, function_name="act") == export.to_c(
        tree, *names, env_name=env.name, function_name="act"
    )
    assert export.to_json(result) == export.to_json(tree, *names, env_name=env.name)
    policy, plain = gj.to_gymnasium_policy(result), gj.to_gymnasium_policy(tree)
    assert policy.feature_names == env.feature_names
    states = np.asarray(result.evaluated.test_set.obs[0, :50])
    assert [policy(s) for s in states] == [plain(s) for s in states]
