"""Report machinery: the context a table gets, a format-agnostic table model, Markdown and LaTeX
writers, figure saving, shared grid helpers, and ``harness report`` itself (``build``).

The tables and figures belong to the environments (``envs/<name>/report.py``) and register in
``harness.registry.REPORTS``. Only this package and those reports import matplotlib, and only
when a figure is drawn. Reports read tracked runs; they never train.
"""

from harness.report.context import Context, Item, Report, datasets_of, figure_item, write_table

__all__ = ["Context", "Item", "Report", "datasets_of", "figure_item", "write_table"]
