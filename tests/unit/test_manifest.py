"""A table refuses runs whose evaluation manifests differ, names the field, and --allow-mixed overrides it."""

import pytest

from harness.report.build import build_reports
from harness.report.manifest import check_fields, manifest, mixed_fields
from harness.tracking import JobRecord, Tracker

METRICS = {"w": 0.0, "p_o1_given_right": 1.0, "p_o1_given_straight": 0.31, "guided_p_right_o1": 0.1,
           "learnt_p_right_o1": 0.12, "abs_error": 0.02}


def log(tracker, seed, fingerprint, torch_version="2.13.0"):
    tags = {"suite": "gridworld-cfg", "budget": "smoke", "method": "discretised", "arch": "mlp_sieve",
            "sampler": '{"w": 0.0}', "seed": str(seed), "env": "gridworld-v0", "dataset": "gridworld",
            "dataset_fingerprint": fingerprint, "device": "cpu", "eval_seed": "0",
            "version.torch": torch_version}
    rec = JobRecord("gridworld-cfg__gridworld-v0__discretised__mlp_sieve__"
                    f"w=0.0__s{seed}__smoke__0000000{seed}",
                    "gridworld-cfg", "FINISHED", {"budget": {"precision": "float32"}}, METRICS, tags)
    return tracker.log_job(rec)


def test_runs_on_different_datasets_get_no_table_until_allowed(tmp_path):
    tracker = Tracker("sqlite:///" + str(tmp_path / "mlflow.db"))
    log(tracker, 0, "aaaaaaaaaaaa")
    log(tracker, 1, "bbbbbbbbbbbb")
    runs = tracker.runs("gridworld-cfg")
    # a run's own tags win over the environment's version tag: the two runs agree on torch
    assert [m.field for m in mixed_fields(runs)] == ["dataset_fingerprint"]
    assert manifest(runs[0])["precision"] == "float32"
    warnings = []
    index = build_reports(tracker, tmp_path / "reports", results=tmp_path / "results", warn=warnings.append)
    assert not (tmp_path / "reports" / "gridworld-cfg" / "smoke" / "gridworld_cfg.md").exists()
    assert "dataset_fingerprint differs: aaaaaaaaaaaa, bbbbbbbbbbbb" in warnings[0]
    assert ("Refused: suite `gridworld-cfg`" in index.read_text()
            and "--allow-mixed dataset_fingerprint" in index.read_text())

    build_reports(tracker, tmp_path / "mixed", results=tmp_path / "results",
                  allow_mixed=["dataset_fingerprint"])
    table = (tmp_path / "mixed" / "gridworld-cfg" / "smoke" / "gridworld_cfg.md").read_text()
    assert ("Mixed evaluations (--allow-mixed): dataset_fingerprint differs: aaaaaaaaaaaa, bbbbbbbbbbbb."
            in table)


def test_the_same_manifest_builds_and_fields_are_checked(tmp_path):
    tracker = Tracker("sqlite:///" + str(tmp_path / "mlflow.db"))
    log(tracker, 0, "aaaaaaaaaaaa")
    log(tracker, 1, "aaaaaaaaaaaa")
    build_reports(tracker, tmp_path / "reports", results=tmp_path / "results", warn=pytest.fail)
    assert "Mixed" not in (tmp_path / "reports" / "gridworld-cfg" / "smoke" / "gridworld_cfg.md").read_text()
    with pytest.raises(ValueError, match="not a manifest field; fields: env, eval_protocol"):
        check_fields(["dataset_fingerprnt"])


def test_runs_csv_and_parquet_come_from_mlflow_search_runs(tmp_path):
    import pandas as pd

    tracker = Tracker("sqlite:///" + str(tmp_path / "mlflow.db"))
    log(tracker, 0, "aaaaaaaaaaaa")
    log(tracker, 1, "aaaaaaaaaaaa")
    build_reports(tracker, tmp_path / "reports", results=tmp_path / "results")
    csv_frame = pd.read_csv(tmp_path / "results" / "runs.csv")
    parquet = pd.read_parquet(tmp_path / "results" / "runs.parquet")
    assert len(csv_frame) == len(parquet) == 2 and set(parquet["experiment"]) == {"gridworld-cfg"}
    assert ({"metrics.learnt_p_right_o1", "params.budget.precision", "tags.dataset_fingerprint", "start_time"}
            <= set(parquet))
    assert sorted(parquet["tags.seed"]) == ["0", "1"]
