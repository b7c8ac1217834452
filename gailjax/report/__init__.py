"""The insight report: a tree's rules with per-leaf statistics, its diagram, state-action and
trajectory plots, and every number, written into one folder (Markdown and self-contained HTML).

    from gailjax.report import write_report
    write_report(extraction, env, expert, "runs/report")
"""

from gailjax.report.leaf_stats import leaf_statistics
from gailjax.report.writer import FIGURES, write_report, write_report_for_tree

__all__ = [
    "FIGURES",
    "leaf_statistics",
    "write_report",
    "write_report_for_tree",
]
