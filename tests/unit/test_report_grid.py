"""The overrides note lists what a cell ran with beyond its budget, the architecture's budget included."""

from pathlib import Path

from harness.protocol import expand
from harness.registry import SUITES
from harness.report.context import Context
from harness.report.grid import overrides_note
from harness.tracking import RunRecord, flatten


def run_of(job, **budget_changes) -> RunRecord:
    params = job.resolved()
    params["budget"] = {**params["budget"], **budget_changes}
    tags = {"method": job.method, "arch": job.arch, "sampler": "{}", "seed": str(job.seed)}
    return RunRecord(job.id, job.suite, "FINISHED", flatten(params), {}, tags)


def test_an_architecture_budget_is_no_override_but_a_changed_field_is():
    suite = SUITES.get("kitchen")
    jobs = {(j.method, j.arch): j for j in expand(suite, "paper", seeds=1)}
    ctx = Context(suite, "paper", [], None, Path("."), Path("."))  # type: ignore[arg-type]
    as_declared = [run_of(jobs[("mse", "transformer")]), run_of(jobs[("mse", "mlp_sieve")])]
    assert overrides_note(ctx, as_declared) == []
    changed = [run_of(jobs[("mse", "transformer")], batch_size=256)]
    assert overrides_note(ctx, changed) == ["mse ran with batch_size=256."]
    # a grid entry's own override is listed: kmeans_residual's fixed learning rate
    note = overrides_note(ctx, [run_of(jobs[("kmeans_residual", "mlp_sieve")])])
    assert note == ["kmeans_residual ran with lr=0.0001, lr_schedule=constant."]
