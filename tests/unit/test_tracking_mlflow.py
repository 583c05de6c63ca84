"""A job's run uses MLflow fully: real start and end times, MLflow's source tags, the dataset as a run input,
the library versions, and its learning curve as a stepped metric, all found through mlflow's own API."""

import mlflow
from mlflow import MlflowClient

from harness.tracking import CURVE, JobRecord, Tracker


def test_a_logged_job_carries_times_sources_dataset_and_curves(tmp_path):
    uri = "sqlite:///" + str(tmp_path / "mlflow.db")
    rec = JobRecord("claw__claw-v0__mse__mlp_sieve__default__s0__smoke__abcdef12", "claw", "FINISHED",
                    {"method": "mse"}, {"score": 0.5},
                    {"dataset": "claw-toys", "dataset_fingerprint": "0123456789ab", "method": "mse"},
                    series={"train/loss": [(32, 1.0), (64, 0.5), (96, 0.25)]},
                    start_ms=1_700_000_000_000, end_ms=1_700_000_090_000)
    run_id = Tracker(uri).log_job(rec)
    mlflow.set_tracking_uri(uri)
    df = mlflow.search_runs(experiment_names=["claw"], output_format="pandas")
    row = df[df.run_id == run_id].iloc[0]
    assert (row["start_time"].value // 1_000_000 == rec.start_ms
            and row["end_time"].value // 1_000_000 == rec.end_ms)
    assert row["tags.mlflow.source.name"] == "harness" and row["tags.mlflow.user"]
    assert len(row["tags.mlflow.source.git.commit"]) == 40  # this checkout's commit
    for pkg in ("gymnasium", "gymnasium-robotics", "scipy", "torch"):
        assert row[f"tags.version.{pkg}"]
    client = MlflowClient(uri)
    inputs = client.get_run(run_id).inputs.dataset_inputs
    assert [(i.dataset.name, i.dataset.digest) for i in inputs] == [("claw-toys", "0123456789ab")]
    assert inputs[0].tags[0].key == "mlflow.data.context" and inputs[0].tags[0].value == "training"
    history = client.get_metric_history(run_id, f"{CURVE}train/loss")
    assert [(m.step, m.value) for m in history] == [(32, 1.0), (64, 0.5), (96, 0.25)]


def test_a_rerun_job_is_read_as_its_latest_run_everywhere_the_reports_look(tmp_path):
    """A job run twice (``--rerun``) keeps both runs in the store; the reports, the runs table, and the
    rescore and the export read through ``Tracker.runs``, only the later one, whatever order the store lists
    them in."""
    import pandas as pd

    from harness.report.build import export_runs

    uri = "sqlite:///" + str(tmp_path / "mlflow.db")
    tracker = Tracker(uri)
    job = "timing__timing-kitchen-v0__mse__mlp_sieve__default__s0__quick__abcdef12"
    later = tracker.log_job(JobRecord(job, "timing", "FINISHED", {}, {"sampling_ms": 0.4}, {"job_id": job},
                                      start_ms=1_700_000_500_000, end_ms=1_700_000_600_000))
    # logged second, started first
    tracker.log_job(JobRecord(job, "timing", "FINISHED", {}, {"sampling_ms": 9.0}, {"job_id": job},
                              start_ms=1_700_000_000_000, end_ms=1_700_000_100_000))
    other = job.replace("mse", "kmeans")
    tracker.log_job(JobRecord(other, "timing", "FINISHED", {}, {"sampling_ms": 0.5}, {"job_id": other},
                              start_ms=1_700_000_000_000, end_ms=1_700_000_100_000))
    assert sorted(r.metrics["sampling_ms"] for r in tracker.runs("timing")) == [0.4, 0.5]
    assert (sorted(r.metrics["sampling_ms"] for r in tracker.runs("timing", superseded=True))
            == [0.4, 0.5, 9.0])
    assert tracker.finished_runs("timing")[job] == later
    table = pd.read_csv(export_runs(tracker, tmp_path / "runs.csv", "timing"))
    assert sorted(table["metrics.sampling_ms"]) == [0.4, 0.5]
