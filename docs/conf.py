"""Sphinx configuration of the gailjax docs: ``python -m sphinx -W --keep-going -b html docs
docs/_build/html`` (``pip install -e ".[docs]"`` first)."""

import os
import shutil
import sys
from pathlib import Path

DOCS = Path(__file__).resolve().parent
ROOT = DOCS.parent
os.environ.setdefault("JAX_PLATFORMS", "cpu")  # autodoc imports JAX: no accelerator probing
sys.path.insert(0, str(ROOT))  # the gailjax beside these docs, installed or not

import gailjax  # noqa: E402

project = "gailjax"
author = "The gailjax developers"
copyright = "The gailjax developers"
release = version = gailjax.__version__

extensions = [
    "myst_nb",  # MyST markdown pages and the notebooks
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "sphinx.ext.mathjax",
    "sphinxarg.ext",  # the CLI reference, from gailjax.cli.build_parser
]

# The notebooks live in notebooks/ (the tests run them from there); they are copied beside
# these pages for each build. Their outputs are not committed: .ci/run's build executes them at
# the small budget (GAILJAX_DOCS_EXECUTE=force GAILJAX_NOTEBOOK_BUDGET=small), so the site shows
# their figures; a plain build renders code and text only (execution takes minutes).
_NOTEBOOKS = DOCS / "notebooks"
shutil.rmtree(_NOTEBOOKS, ignore_errors=True)
_NOTEBOOKS.mkdir()
for notebook in sorted((ROOT / "notebooks").glob("*.ipynb")):
    shutil.copy2(notebook, _NOTEBOOKS / notebook.name)
nb_execution_mode = os.environ.get("GAILJAX_DOCS_EXECUTE", "off")
nb_execution_timeout = 900
nb_execution_raise_on_error = True  # a notebook that fails fails the build
nb_execution_show_tb = True

myst_enable_extensions = ["dollarmath", "amsmath", "colon_fence", "deflist"]
myst_heading_anchors = 3
source_suffix = {".rst": "restructuredtext", ".md": "myst-nb", ".ipynb": "myst-nb"}
# performance_results.md is made by benchmarks/render_results.py and included by performance.md
exclude_patterns = ["_build", "Thumbs.db", ".DS_Store", "performance_results.md"]

autodoc_member_order = "bysource"
autodoc_typehints = "description"
autodoc_default_options = {"show-inheritance": False}
napoleon_google_docstring = True
napoleon_numpy_docstring = False

html_theme = "furo"
html_title = f"gailjax {release}"
html_static_path = ["_static"]
