"""Kitchen reports, one module a table family: ``tables`` (the paper's main, task, time and guidance tables),
``paper`` (each beside the paper's values), ``figures`` (time to complete tasks, sampled actions, learning
curves), ``cost`` (the cost-quality frontier) and ``ablation`` (the diffusion study); ``common`` holds the
dataset's facts, labels and reference rows they share. Importing the package registers them all."""

from envs.kitchen.report import ablation, cost, figures, paper, tables  # noqa: F401  (registers the reports)
from envs.kitchen.report.common import state_w_note  # noqa: F401  (the State W protocol note, and its test)
