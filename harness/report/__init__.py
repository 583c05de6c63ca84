"""Reports: a format-agnostic table model, Markdown and LaTeX writers, figures, the index.

Only this package imports matplotlib. Reports read tracked runs; they never train.
"""
