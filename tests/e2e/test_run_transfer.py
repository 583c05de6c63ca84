"""A grid carried to another store: export, import, resume, and a report built from the export alone."""

import json

import pandas as pd

from harness.cli import main
from harness.protocol import expand
from harness.registry import SUITES
from harness.tracking import Tracker
from tests.e2e.test_claw_pipeline import harness

GRID = ("--suite", "claw", "--budget", "smoke", "--methods", "mse,diffusion_bc,diffusion_x", "--archs",
        "mlp_sieve")


def cli(capsys, *args):
    """``harness ARGS`` in this process (no interpreter start-up): (exit status, stdout, stderr)."""
    code = main(list(args))
    out = capsys.readouterr()
    return code, out.out, out.err


def test_export_import_resume_and_report_from_the_export(workdir, capsys):
    first = harness("run", *GRID, "--workers", "1", cwd=workdir)
    assert first.returncode == 0, first.stderr[-3000:]
    n = len(expand(SUITES.get("claw"), "smoke", methods=["mse", "diffusion_bc", "diffusion_x"],
                   archs=["mlp_sieve"]))
    assert f"{n} finished, 0 failed" in first.stdout
    code, _, err = cli(capsys, "report")
    assert code == 0, err
    table = (workdir / "reports/claw/smoke/claw_metrics.md").read_text()

    code, out, err = cli(capsys, "export", "--to", "ref", "--suite", "claw", "--max-artifact-kb", "64")
    assert code == 0, err
    assert f"{n} runs exported to ref" in out
    runs = [json.loads(line) for line in (workdir / "ref/runs.jsonl").read_text().splitlines()]
    assert len(runs) == n and all(any(p == "model.pt" for p, _ in r["left_out"]) for r in runs)
    assert not any(p.suffix == ".pt" for p in (workdir / "ref").rglob("*"))

    # another store (another machine, another sitting): the grid continues where the export left it
    other = "sqlite:///" + str(workdir / "other" / "mlflow.db")
    code, out, err = cli(capsys, "import", "ref", "--tracking-uri", other)
    assert code == 0, err
    assert f"{n} runs imported" in out
    code, out, _ = cli(capsys, "import", "ref", "--tracking-uri", other)
    assert f"0 runs imported into {other}; {n} already there" in out
    code, out, err = cli(capsys, "run", *GRID, "--tracking-uri", other)
    assert code == 0, err
    assert f"{n} done, 0 to run" in out
    assert len(Tracker(other).runs("claw", status=None)) == n

    # the published tables rebuild from the export alone, number for number, with the runs table beside the
    # page; the results folder's own table (the first store's) is left alone
    own = (workdir / "results/runs.csv").read_bytes()
    code, _, err = cli(capsys, "report", "--from", "ref", "--out", "published")
    assert code == 0, err
    assert (workdir / "published/claw/smoke/claw_metrics.md").read_text() == table
    assert (workdir / "results/runs.csv").read_bytes() == own
    published = pd.read_csv(workdir / "published/runs.csv")
    assert len(published) == n
    assert "the export `ref`" in (workdir / "published/index.md").read_text()
    # the page names the runs by the export's ids (its temporary store's are new each time), so building it
    # again from the same export gives the same page, intervals included (they are seeded by those ids)
    ids = {r["run_id"] for r in runs}
    assert set(published["origin"]) == ids and list(published["run_id"]) == list(published["origin"])
    assert published["artifact_uri"].isna().all()  # the temporary store's paths name nothing that stays
    page = (workdir / "published/index.html").read_text()
    assert all(f'id="run-{i}"' in page for i in ids)
    code, _, err = cli(capsys, "report", "--from", "ref", "--out", "again")
    assert code == 0, err
    assert (workdir / "again/index.html").read_text() == page
    assert (workdir / "again/index.md").read_text() == (workdir / "published/index.md").read_text()


def test_bad_transfer_input_is_one_line(workdir, capsys):
    for args, expect in [
        (("export",), "--to is required"),
        (("export", "--to", "x", "--suite", "nope"), "valid"),
        (("import", "missing"), "missing: no such export folder"),
        (("report", "--from", "missing"), "missing: no such export folder"),
        (("report", "--from", "a", "--tracking-uri", "sqlite:///b.db"), "give one"),
        # an impossible or unwritable folder is refused before the store is opened: nothing is written
        (("export", "--to", "/proc/x/y"), "cannot export to /proc/x/y: No such file or directory (/proc/x)"),
        (("export", "--to", "/proc/y"), "cannot export to /proc/y: "),
        (("export", "--to", "afile/y"), "cannot export to afile/y: afile is a file, not a folder"),
        (("export", "--to", "."), "names no folder of its own"),
    ]:
        (workdir / "afile").write_text("x")
        before = sorted(workdir.rglob("*"))
        code, out, err = cli(capsys, *args)
        assert code == 2, (args, out, err)
        assert len(err.strip().splitlines()) == 1 and expect in err, (args, err)
        assert args[0] != "export" or sorted(workdir.rglob("*")) == before, args  # no store, no .partial
