"""The docs keep up with the code, without building them (`.ci/run` builds them with -W):
every public name has an API entry, and the version a user cites is the package's."""

import re
import tomllib
import types
from pathlib import Path

import gailjax

ROOT = Path(__file__).resolve().parents[1]
API = ROOT / "docs" / "api"
DIRECTIVE = re.compile(
    r"^\.\. (?:auto|py:)?(?:function|class|data|module)::\s+gailjax\.(\w+)\s*$", re.M
)


def test_every_public_name_has_an_api_entry():
    documented = set()
    for page in API.glob("*.rst"):
        documented |= set(DIRECTIVE.findall(page.read_text()))
    missing = sorted(set(gailjax.__all__) - documented)
    assert not missing, f"not in docs/api/*.rst: {missing}; add an autodoc entry for each"
    assert not sorted(documented - set(gailjax.__all__) - {"cache", "errors"})


def test_citation_version_is_the_package_version_and_the_changelog_has_it():
    citation = (ROOT / "CITATION.cff").read_text()
    (cited,) = re.findall(r'^version:\s*"?([^"\n]+)"?\s*$', citation, flags=re.M)
    pyproject = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["version"]
    assert cited == pyproject == gailjax.__version__
    assert re.search(r"^cff-version: 1\.2\.0$", citation, flags=re.M)
    assert "Using Decision Trees produced by Generative Adversarial Imitation" in citation
    sections = re.findall(r"^## \[?([^\]\s]+)", (ROOT / "CHANGELOG.md").read_text(), flags=re.M)
    assert cited in sections or "Unreleased" in sections


def test_the_old_names_still_work_for_one_release():
    from gailjax import job, protocol, sweep

    assert gailjax.evaluate is gailjax.episode_returns
    assert sweep.RunSpec is sweep.GridRun
    assert protocol.Evaluated is protocol.EvaluationWithEpisodes
    result = types.SimpleNamespace(expert_source="zoo")  # the property reads only this field
    assert job.Result.expert_spec.fget(result) == "zoo"
