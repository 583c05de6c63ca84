"""``harness run`` refuses, before training, to add runs to a suite whose finished runs of the same env and
budget were trained on other demonstrations (another dataset fingerprint: the dataset built again on another
kind of CPU gives other bytes), since ``harness report`` would refuse the mixed table; ``--allow-other-data``
trains anyway, and a rerun of just the runs that differ needs no flag."""

from harness.cli import main
from harness.tracking import Tracker

GRID = ("run", "--suite", "claw", "--budget", "smoke", "--archs", "mlp_sieve", "--workers", "1", "--seeds",
        "1")


def test_a_grid_is_not_continued_on_other_demonstrations(workdir, capsys):
    assert main([*GRID, "--methods", "mse"]) == 0
    tracker = Tracker()
    (run,) = tracker.runs("claw")
    here = run.tags["dataset_fingerprint"]
    # as if trained on a dataset built elsewhere
    tracker.set_tag(run.run_id, "dataset_fingerprint", "0123456789ab")
    capsys.readouterr()

    assert main([*GRID, "--methods", "mse,discretised"]) == 2
    err = capsys.readouterr().err
    assert (f"claw-v0, budget smoke: the demonstrations here have fingerprint {here}, but 1 finished run "
            "of suite claw") in err
    assert "trained on 0123456789ab" in err and "--allow-other-data" in err
    assert [r.tags["method"] for r in tracker.runs("claw")] == ["mse"]  # nothing trained

    # the job already done is skipped, not checked: nothing to run, nothing to refuse
    assert main([*GRID, "--methods", "mse"]) == 0
    # a rerun of the differing run itself replaces it, so it mixes nothing
    assert main([*GRID, "--methods", "mse", "--rerun"]) == 0
    assert {r.tags["dataset_fingerprint"] for r in tracker.runs("claw")} == {here}

    tracker.set_tag(tracker.runs("claw")[0].run_id, "dataset_fingerprint", "0123456789ab")
    assert main([*GRID, "--methods", "mse,discretised", "--allow-other-data"]) == 0
    assert (sorted(r.tags["dataset_fingerprint"] for r in tracker.runs("claw"))
            == sorted([here, "0123456789ab"]))
