"""The README's promises stay true: two set-up commands, and a Python example that runs."""

import re
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"


def _blocks(language):
    return re.findall(rf"```{language}\n(.*?)```", README.read_text(), flags=re.S)


def test_exactly_two_setup_commands_and_ci_runs_the_test_one():
    commands = _blocks("bash")
    assert len(commands) == 2
    install_and_run, run_tests = (c.strip() for c in commands)
    assert "pip install -e ." in install_and_run and "gailjax extract" in install_and_run
    test_command = run_tests.split("&&")[-1].strip()
    ci = (README.parent / ".ci" / "run").read_text()
    assert test_command in ci


def test_every_test_the_promises_table_names_exists():
    text = README.read_text()
    table = text[text.index("## Errors and guarantees") : text.index("## Notebooks")]
    named = set(re.findall(r"`(test_[a-z0-9_]+)`", table))
    sources = "".join(p.read_text() for p in (README.parent / "tests").glob("test_*.py"))
    assert len(named) > 30
    assert not sorted(n for n in named if f"def {n}(" not in sources)


def test_python_example_runs(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # the example saves into runs/
    (example,) = _blocks("python")
    exec(compile(example, str(README), "exec"), {})
