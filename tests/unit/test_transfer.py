"""Export and import of runs: everything a report reads comes back, big artifacts stay behind."""

import json

import pytest

from harness.tracking import JobRecord, Tracker
from harness.transfer import IMPORTED_FROM, TransferError, export_runs, import_runs, read_export


def _store(path):
    t = Tracker("sqlite:///" + str(path / "mlflow.db"))
    t.check()
    return t


def _log(tracker, tmp_path, job_id, loss, suite="claw"):
    art = tmp_path / "stage" / job_id
    art.mkdir(parents=True)
    (art / "summary.json").write_text(json.dumps({"loss": loss}))
    (art / "model.pt").write_bytes(b"x" * 4096)
    series = {"train/loss": [(64, loss * 2), (128, loss)], "tasks_mean": [(64, 0.5)]}
    rec = JobRecord(job_id, suite, "FINISHED", {"method": "mse", "budget": {"name": "smoke", "lr": 1e-3}},
                    {"wasserstein": loss, "train/seconds": 1.5}, {"budget": "smoke", "seed": "0"}, art,
                    series)
    return tracker.log_job(rec)


def test_export_then_import_gives_back_every_run(tmp_path):
    src = _store(tmp_path / "a")
    ids = [_log(src, tmp_path, f"job{i}", 0.1 * (i + 1)) for i in range(2)]
    summary = export_runs(src, tmp_path / "export", max_artifact_bytes=1024)
    assert (summary.runs, summary.artifacts, summary.left_out) == (2, 2, 2)
    runs = read_export(tmp_path / "export")
    assert ([r["left_out"] for r in runs] == [[["model.pt", 4096]]] * 2
            and runs[0]["artifacts"] == ["summary.json"])

    dst = _store(tmp_path / "b")
    assert import_runs(dst, tmp_path / "export").imported == 2
    before = {r.tags["job_id"]: r for r in src.runs("claw")}
    after = {r.tags["job_id"]: r for r in dst.runs("claw")}
    assert dst.finished_job_ids("claw") == src.finished_job_ids("claw") == {"job0", "job1"}
    for job, run in after.items():
        old = before[job]
        assert run.params == old.params and run.metrics == old.metrics
        assert run.tags[IMPORTED_FROM] == old.run_id and old.run_id in ids
        assert {k: v for k, v in run.tags.items() if k != IMPORTED_FROM and not k.startswith("mlflow.")} == \
            {k: v for k, v in old.tags.items() if not k.startswith("mlflow.")}
        for name in ("train/loss", "tasks_mean"):
            assert dst.curve(run.run_id, name) == src.curve(old.run_id, name)
        got = dst.download(run.run_id, "summary.json", tmp_path / "dl" / job)
        assert json.loads(got.read_text()) == {"loss": old.metrics["wasserstein"]}
        a, b = dst.client.get_run(run.run_id).info, src.client.get_run(old.run_id).info
        assert (a.start_time, a.end_time) == (b.start_time, b.end_time)
    # importing again adds nothing; a job already finished in the target is not imported
    assert (import_runs(dst, tmp_path / "export").skipped, len(dst.runs("claw", status=None))) == (2, 2)


def test_an_update_replaces_one_suites_runs_and_keeps_every_other_byte_for_byte(tmp_path):
    old = _store(tmp_path / "a")
    replaced = _log(old, tmp_path, "job0", 0.1)
    kept = _log(old, tmp_path, "job9", 0.3, suite="other")
    export_runs(old, tmp_path / "export", max_artifact_bytes=1024)
    kept_line = next(line for line in (tmp_path / "export" / "runs.jsonl").read_text().splitlines()
                     if kept in line)

    new = _store(tmp_path / "b")  # the claw retrained in another store
    retrained = _log(new, tmp_path, "job1", 0.2)
    s = export_runs(new, tmp_path / "export", suite="claw", max_artifact_bytes=1024, update=True)
    assert (s.runs, s.artifacts, s.left_out) == (2, 2, 2)
    lines = (tmp_path / "export" / "runs.jsonl").read_text().splitlines()
    assert kept_line in lines and not any(replaced in line for line in lines)
    assert {(r["experiment"], r["tags"]["job_id"]) for r in read_export(tmp_path / "export")} == \
        {("claw", "job1"), ("other", "job9")}
    art = tmp_path / "export" / "artifacts"
    assert sorted(p.name for p in art.iterdir()) == sorted([kept, retrained])
    assert json.loads((art / kept / "summary.json").read_text()) == {"loss": 0.3}
    manifest = json.loads((tmp_path / "export" / "manifest.json").read_text())
    assert (manifest["runs"], manifest["suite"], manifest["budget"]) == (2, "all", "all")

    with pytest.raises(TransferError, match="name the suite with --suite"):
        export_runs(new, tmp_path / "export", update=True)
    with pytest.raises(TransferError, match="no finished runs of suite claw, budget paper"):
        export_runs(new, tmp_path / "export", suite="claw", budget="paper", update=True)
    assert (tmp_path / "export" / "runs.jsonl").read_text().splitlines() == lines
    with pytest.raises(TransferError, match="no export to update"):
        export_runs(new, tmp_path / "none", suite="claw", update=True)
    assert not (tmp_path / "none").exists()


def test_a_job_finished_in_the_target_is_not_imported(tmp_path):
    src, dst = _store(tmp_path / "a"), _store(tmp_path / "b")
    _log(src, tmp_path, "job0", 0.1)
    _log(dst, tmp_path / "other", "job0", 0.2)
    export_runs(src, tmp_path / "export")
    s = import_runs(dst, tmp_path / "export")
    assert (s.imported, s.skipped) == (0, 1)
    assert [r.metrics["wasserstein"] for r in dst.runs("claw")] == [0.2]


def test_bad_export_folders_fail_with_the_file_and_the_fault(tmp_path):
    with pytest.raises(TransferError, match="no such export folder"):
        read_export(tmp_path / "missing")
    (tmp_path / "e").mkdir()
    with pytest.raises(TransferError, match="needs manifest.json and runs.jsonl"):
        read_export(tmp_path / "e")
    (tmp_path / "e" / "manifest.json").write_text('{"format": 99}')
    (tmp_path / "e" / "runs.jsonl").write_text("")
    with pytest.raises(TransferError, match="format 99; this harness reads format 1"):
        read_export(tmp_path / "e")
    (tmp_path / "e" / "manifest.json").write_text('{"format": 1}')
    (tmp_path / "e" / "runs.jsonl").write_text('{"run_id": "x"}\n')
    with pytest.raises(TransferError, match=r"runs.jsonl, line 1: missing field\(s\) experiment"):
        read_export(tmp_path / "e")


def test_an_interrupted_export_leaves_the_previous_one(tmp_path, monkeypatch):
    src = _store(tmp_path / "a")
    _log(src, tmp_path, "job0", 0.1)
    export_runs(src, tmp_path / "export")
    from harness import transfer

    def boom(*a, **k):
        raise OSError("disk full")

    monkeypatch.setattr(transfer, "_copy_artifacts", boom)
    _log(src, tmp_path, "job1", 0.2)
    with pytest.raises(OSError):
        export_runs(src, tmp_path / "export")
    assert [r["tags"]["job_id"] for r in read_export(tmp_path / "export")] == ["job0"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a", "export", "stage"]  # no partial folder


def test_an_export_to_a_folder_it_cannot_write_is_one_error_and_writes_nothing(tmp_path):
    import os

    src = _store(tmp_path / "a")
    _log(src, tmp_path, "job0", 0.1)
    (tmp_path / "afile").write_text("x")
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("kept")
    before = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*"))
    bad = [("/proc/x/y", r"cannot export to /proc/x/y: No such file or directory \(/proc/x\)"),
           ("/proc/y", r"cannot export to /proc/y: .*\(/proc/y.partial\)"),
           (tmp_path / "afile" / "y", r"afile is a file, not a folder"),
           (tmp_path / "afile", r"it is a file or a link, not a folder"),
           (tmp_path / "mine", r"holds no export \(no manifest.json and runs.jsonl\)"),  # never replaced
           ("/proc", r"holds no export"), ("/", r"names no folder of its own")]
    if os.geteuid() != 0:  # root writes anywhere
        (tmp_path / "ro").mkdir(mode=0o555)
        before = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*"))
        bad.append((tmp_path / "ro" / "new" / "export", r"Permission denied"))
    for dest, why in bad:
        with pytest.raises(TransferError, match=why):
            export_runs(src, dest)
        assert sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*")) == before, dest
    assert (tmp_path / "mine" / "notes.txt").read_text() == "kept"
    # a new folder, parents and all, or an earlier export, is written
    assert export_runs(src, tmp_path / "new" / "deep" / "export").runs == 1
    assert export_runs(src, tmp_path / "new" / "deep" / "export").runs == 1
    assert sorted(p.name for p in (tmp_path / "new" / "deep").iterdir()) == ["export"]
