"""A grid carried to another store: export, import, resume, and a report built from the export alone."""

import json

from harness.protocol import expand
from harness.registry import SUITES
from harness.tracking import Tracker
from tests.e2e.test_claw_pipeline import harness

GRID = ("--suite", "claw", "--budget", "smoke", "--methods", "mse,diffusion_bc,diffusion_x", "--archs", "mlp_sieve")


def test_export_import_resume_and_report_from_the_export(workdir):
    first = harness("run", *GRID, "--workers", "1", cwd=workdir)
    assert first.returncode == 0, first.stderr[-3000:]
    n = len(expand(SUITES.get("claw"), "smoke", methods=["mse", "diffusion_bc", "diffusion_x"], archs=["mlp_sieve"]))
    assert f"{n} finished, 0 failed" in first.stdout
    rep = harness("report", cwd=workdir)
    assert rep.returncode == 0, rep.stderr[-3000:]
    table = (workdir / "reports/claw/smoke/claw_metrics.md").read_text()

    exp = harness("export", "--to", "ref", "--suite", "claw", "--max-artifact-kb", "64", cwd=workdir)
    assert exp.returncode == 0, exp.stderr[-3000:]
    assert f"{n} runs exported to ref" in exp.stdout
    runs = [json.loads(line) for line in (workdir / "ref/runs.jsonl").read_text().splitlines()]
    assert len(runs) == n and all(any(p == "model.pt" for p, _ in r["left_out"]) for r in runs)
    assert not any(p.suffix == ".pt" for p in (workdir / "ref").rglob("*"))

    # another store (another machine, another sitting): the grid continues where the export left it
    other = "sqlite:///" + str(workdir / "other" / "mlflow.db")
    imp = harness("import", "ref", "--tracking-uri", other, cwd=workdir)
    assert imp.returncode == 0, imp.stderr[-3000:]
    assert f"{n} runs imported" in imp.stdout
    again = harness("import", "ref", "--tracking-uri", other, cwd=workdir)
    assert f"0 runs imported into {other}; {n} already there" in again.stdout
    resumed = harness("run", *GRID, "--tracking-uri", other, cwd=workdir)
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    assert f"{n} done, 0 to run" in resumed.stdout
    assert len(Tracker(other).runs("claw", status=None)) == n

    # the published tables rebuild from the export alone, number for number
    frm = harness("report", "--from", "ref", "--out", "published", cwd=workdir)
    assert frm.returncode == 0, frm.stderr[-3000:]
    assert (workdir / "published/claw/smoke/claw_metrics.md").read_text() == table
    assert "the export `ref`" in (workdir / "published/index.md").read_text()


def test_bad_transfer_input_is_one_line(workdir):
    for args, expect in [
        (("export",), "--to is required"),
        (("export", "--to", "x", "--suite", "nope"), "valid"),
        (("import", "missing"), "missing: no such export folder"),
        (("report", "--from", "missing"), "missing: no such export folder"),
        (("report", "--from", "a", "--tracking-uri", "sqlite:///b.db"), "give one"),
    ]:
        r = harness(*args, cwd=workdir)
        assert r.returncode == 2, (args, r.stdout, r.stderr)
        assert len(r.stderr.strip().splitlines()) == 1 and expect in r.stderr, (args, r.stderr)
