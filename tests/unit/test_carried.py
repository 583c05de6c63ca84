"""Dataset facts carried in an export: a report built from the export alone gives the tables the local data
gives, and runs trained on CPU-dependent data are labelled from what they recorded."""

import json
import shutil

import pytest

from envs.kitchen import dataset as kd
from harness.report import carried
from harness.report.build import build_reports
from harness.tracking import JobRecord, Tracker
from harness.transfer import export_runs as export
from harness.transfer import import_runs, read_export

METRICS = {"tasks_ge_1": 1.0, "tasks_ge_2": 0.5, "tasks_ge_3": 0.25, "tasks_ge_4": 0.0, "tasks_ge_5": 0.0,
           "tasks_mean": 1.75, "tasks_wasserstein": 1.5, "tasks_wasserstein_counts": 2.0,
           "time_wasserstein": 30.0, "time_wasserstein/1": 20.0, "time_wasserstein/2": 40.0,
           "state_wasserstein": 0.5, "density": 0.8, "coverage": 0.6}


def _store(path):
    t = Tracker("sqlite:///" + str(path / "mlflow.db"))
    t.check()
    return t


def _kitchen_runs(tracker, data, precision="bfloat16"):
    for seed in (0, 1):
        tags = {"budget": "smoke", "seed": str(seed), "method": "mse", "arch": "mlp_sieve",
                "env": "kitchen-v0", "dataset": data.name, "dataset_fingerprint": data.fingerprint}
        tracker.log_job(JobRecord(f"kitchen__mse__s{seed}", "kitchen", "FINISHED",
                                  {"method": "mse", "budget": {"name": "smoke", "precision": precision}},
                                  {k: v + 0.1 * seed for k, v in METRICS.items()}, tags))


def _files(root):
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def test_a_report_from_an_export_reads_the_facts_it_carries_as_the_local_data_gives_them(tmp_path,
                                                                                         monkeypatch):
    data = kd.load(kd.data_dir() / "kitchen-imported")  # the session's small imported set (tests/conftest.py)
    monkeypatch.setattr("envs.kitchen.report.common.CPU_DEPENDENT_GENERATORS", (data.manifest["generator"],))
    src = _store(tmp_path / "a")
    _kitchen_runs(src, data)
    build_reports(src, tmp_path / "local", results=None)
    summary = export(src, tmp_path / "export")
    assert summary.runs == 2
    key = f"{data.name}-{data.fingerprint}"
    facts = tmp_path / "export" / "datasets" / key
    assert sorted(p.name for p in facts.iterdir()) == ["facts.json", f"{data.name}_card.md",
                                                       f"{data.name}_card.pdf", f"{data.name}_card.png"]
    manifest = json.loads((tmp_path / "export" / "manifest.json").read_text())
    assert manifest["datasets"] == {key: carried.COMPUTED}
    assert len(manifest["labels"]) == 1 and manifest["labels"][0].startswith(
        "suite kitchen, budget smoke: Trained on old CPU-dependent data and in bfloat16: 2 of 2 runs")
    assert len(read_export(tmp_path / "export")) == 2

    # another machine: no demonstrations at all, only the export
    monkeypatch.setenv("HARNESS_DATA_DIR", str(tmp_path / "no-data"))
    dst = _store(tmp_path / "b")
    import_runs(dst, tmp_path / "export")
    build_reports(dst, tmp_path / "remote", results=None, export=tmp_path / "export")
    local, remote = _files(tmp_path / "local" / "kitchen"), _files(tmp_path / "remote" / "kitchen")
    assert set(local) == set(remote) and f"smoke/{data.name}_card.pdf" in local
    assert [k for k in local if local[k] != remote[k]] == []
    main = (tmp_path / "remote" / "kitchen" / "smoke" / "kitchen_main.md").read_text()
    assert "| dataset | demonstrations sub-sampled |" in main
    assert f"- Trained on old CPU-dependent data and in bfloat16: 2 of 2 runs (dataset {data.name} " in main
    index = (tmp_path / "remote" / "index.md").read_text()
    assert "- suite `kitchen`, budget `smoke`: Trained on old CPU-dependent data and in bfloat16" in index
    # exported again where the data is not, the facts the replaced export carried stay, as they were
    again = tmp_path / "again"
    shutil.copytree(tmp_path / "export", again)
    export(dst, again)
    assert (again / "datasets" / key / "facts.json").read_bytes() == (facts / "facts.json").read_bytes()
    assert json.loads((again / "manifest.json").read_text())["datasets"] == {key: carried.COMPUTED}
    # without the export's facts the reference rows and the card are left out, and the page says so
    build_reports(dst, tmp_path / "bare", results=None)
    bare = (tmp_path / "bare" / "kitchen" / "smoke" / "kitchen_main.md").read_text()
    assert "Reference rows left out" in bare and not (tmp_path / "bare" / "kitchen" / "smoke" /
                                                      f"{data.name}_card.md").exists()


def test_labels_come_from_what_the_runs_recorded():
    from harness.tracking import RunRecord

    def run(fp, precision):
        return RunRecord("r", "kitchen", "FINISHED", {"budget.precision": precision}, {},
                         {"dataset": "k", "dataset_fingerprint": fp})

    old = carried.Facts("k", "aaa", {"cpu_dependent": True, "built_on": "Intel Xeon machines",
                                     "manifest": {"generator": "kitchen-demo-2"}})
    new = carried.Facts("k", "bbb", {"cpu_dependent": False, "manifest": {"generator": "kitchen-demo-3"}})
    runs = [run("aaa", "bfloat16"), run("aaa", "bfloat16"), run("aaa", "float32"), run("bbb", "bfloat16")]
    lines = carried.labels(runs, {f.key: f for f in (old, new)})
    assert len(lines) == 2
    assert (lines[0].startswith("Trained on old CPU-dependent data and in bfloat16: 2 of 4 runs (dataset k "
                                "aaa from generator kitchen-demo-2")
            and "built on Intel Xeon machines" in lines[0])
    assert lines[1].startswith("Trained on old CPU-dependent data: 1 of 4 runs") and "float32" in lines[1]
    assert all(line.endswith("Kept, labelled, until the grid is trained again.") for line in lines)
    assert carried.labels(runs, {new.key: new}) == []


def test_broken_facts_in_an_export_are_one_error_naming_the_file(tmp_path):
    d = tmp_path / "datasets" / "k-aaa"
    d.mkdir(parents=True)
    (d / "facts.json").write_text('{"name": "k", "fingerprint": "aaa", "source": "s", "values": {}, '
                                  '"files": ["card.png"]}')
    with pytest.raises(ValueError, match=r"facts.json: names card.png, which is not beside it"):
        carried.read(tmp_path)
    (d / "facts.json").write_text("{")
    with pytest.raises(ValueError, match="facts.json: not the facts of a dataset"):
        carried.read(tmp_path)
