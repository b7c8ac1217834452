"""Sweeps: grids of runs, a results store that loses nothing, and the paper's tables.

The rooms: :mod:`~gailjax.sweep.grid` (the runs a grid names), :mod:`~gailjax.sweep.tasks`
(runs cut into tasks, and how a task runs), the engines :mod:`~gailjax.sweep.local` and
:mod:`~gailjax.sweep.ray_engine`, the driver :mod:`~gailjax.sweep.runner` (:func:`run_grid`),
:mod:`~gailjax.sweep.store` (the rows and their checks) and :mod:`~gailjax.sweep.tables`.
"""

from gailjax.sweep.grid import GridRun, RunSpec, paper_grid
from gailjax.sweep.store import Store
from gailjax.sweep.tables import comparison_table, mean_ci95, paper_table

__all__ = [
    "GridRun",
    "RunSpec",  # the old name of GridRun (kept for one release)
    "Store",
    "comparison_table",
    "mean_ci95",
    "paper_grid",
    "paper_table",
    "run_grid",
]


def __getattr__(name: str):
    """``run_grid`` loads on first use: the tables and the store need no JAX."""
    if name == "run_grid":
        from gailjax.sweep.runner import run_grid

        return run_grid
    raise AttributeError(f"module 'gailjax.sweep' has no attribute {name!r}")
