"""Sweeps: grids of runs, a results store that loses nothing, and the paper's tables."""

from gailjax.sweep.grid import RunSpec, paper_grid
from gailjax.sweep.store import Store
from gailjax.sweep.tables import comparison_table, mean_ci95, paper_table

__all__ = ["RunSpec", "Store", "comparison_table", "mean_ci95", "paper_grid", "paper_table"]
