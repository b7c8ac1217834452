"""The README's promises stay true: two set-up commands, a Python example that runs, and the
docs' promises table ("Errors and guarantees") names only tests that exist."""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
ERRORS = ROOT / "docs" / "errors.md"  # the promises table, moved from the README
PYTHON_TOUR = ROOT / "docs" / "guide" / "python-api.md"  # the README's long example, moved


def _blocks(language, path=README):
    return re.findall(rf"```{language}\n(.*?)```", path.read_text(), flags=re.S)


def test_exactly_two_setup_commands_and_ci_runs_the_test_one():
    commands = _blocks("bash")
    assert len(commands) == 2
    install_and_run, run_tests = (c.strip() for c in commands)
    assert "pip install -e ." in install_and_run and "gailjax extract" in install_and_run
    test_command = run_tests.split("&&")[-1].strip()
    ci = (README.parent / ".ci" / "run").read_text()
    assert test_command in ci


def test_every_test_the_promises_table_names_exists():
    text = ERRORS.read_text()
    start = text.index("# Errors and guarantees")
    table = text[start : text.find("\n## ", start) if "\n## " in text[start:] else len(text)]
    named = set(re.findall(r"`(test_[a-z0-9_]+)`", table))
    sources = "".join(p.read_text() for p in (README.parent / "tests").glob("test_*.py"))
    assert len(named) > 30
    assert not sorted(n for n in named if f"def {n}(" not in sources)


def test_python_examples_run_and_the_readme_shows_what_the_main_job_prints(tmp_path, monkeypatch):
    """The example runs; its first call is the main job (``gailjax extract``'s defaults), so
    the rules and numbers the README shows for the default run are what a clone prints."""
    monkeypatch.chdir(tmp_path)  # the examples save into runs/
    (example,) = _blocks("python")
    assert len(example.strip().splitlines()) <= 12  # the README's is a short one
    scope = {}
    exec(compile(example, str(README), "exec"), scope)
    result = scope["result"]
    from gailjax import cli
    from gailjax.settings import ALGORITHM_INFO

    default = cli.build_parser().parse_args(["extract"]).algo
    assert result.algorithm == default  # the example's config is the CLI's default one
    assert result.extraction.config["depth"] == ALGORITHM_INFO[default].config().depth
    (shown,) = _blocks("text")
    assert shown.strip() == result.rules.strip()
    text = README.read_text()
    record = result.record
    # the numbers as printed; another CPU than the README's (it says which) may round the
    # expert network's matrix products differently (their kernels dispatch on the CPU), and
    # a tie broken the other way changes an episode: an AMD EPYC with AVX-512 printed 86.7%
    # where the README's AVX2 one printed 86.8%, with the same rules and reward
    shown_numbers = re.search(
        r"\(([\d.]+) of 500 over 100 evaluation episodes\), picks\s+the expert's action on "
        r"([\d.]+)% of the expert's states and on ([\d.]+)% of its own",
        text,
    )
    assert shown_numbers, "the README's sentence with the main job's numbers"
    reward, on_expert, on_own = (float(x) for x in shown_numbers.groups())
    assert abs(record.reward.mean - reward) <= 0.5
    assert abs(100 * record.fidelity_expert_states - on_expert) <= 0.3
    assert abs(100 * record.fidelity_own_states - on_own) <= 0.3


# slow: the docs' whole Python tour (GAIL with all options compiled, ~30 s); the default run
# keeps the README's example above, and .ci/run runs this after the README's command
@pytest.mark.slow
def test_the_python_tour_runs(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tour,) = _blocks("python", PYTHON_TOUR)
    exec(compile(tour, str(PYTHON_TOUR), "exec"), {})
