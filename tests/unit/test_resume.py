"""A training run killed part way goes on from its resume file and ends exactly where an unbroken run ends."""

import json

import numpy as np
import pytest
import torch

from harness.api import Dataset
from harness.job import resume_path, run_task
from harness.registry import METHODS
from harness.resume import ResumeFile
from harness.specs import Budget
from tests.unit.test_learning_curves import gridworld_jobs


class Killed(Exception):
    """Stands for the process dying: raised from the progress callback."""


def kill_at(at: int, seen: list | None = None):
    def progress(step, total, loss):
        if seen is not None:
            seen.append(step)
        if step == at:
            raise Killed(f"killed at step {step}")
    return progress


def toy() -> Dataset:
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(96, 2, 5)).astype(np.float32)
    acts = np.tanh(obs.reshape(96, -1)[:, :3]) + 0.1 * rng.normal(size=(96, 3))
    return Dataset("toy", obs, acts.astype(np.float32), "toy")


@pytest.mark.parametrize("method", ["mse", "diffusion_bc", "kmeans_residual"])
def test_a_killed_fit_resumes_to_the_same_weights(tmp_path, method):
    """6 steps an epoch, 42 steps; a resume file after every step; killed at step 27 mid-epoch, before its
    file was written (the last file at step 26). The resumed model's weights, fitted state and final loss
    equal an unbroken run's to the bit, and a resume file written for another budget is ignored."""
    cls = METHODS.get(method)
    budget = Budget(name="smoke", epochs=7, batch_size=16, lr=1e-3, lr_schedule="cosine")
    whole = cls(cls.Config(), (2, 5), 3, "mlp_sieve", seed=3)
    expected = whole.fit(toy(), budget)

    curve: list[int] = []  # the caller's record of the run, saved with the resume file
    resume = ResumeFile(tmp_path / "r.pt", extra={"curve": curve}, every_s=0)
    first = cls(cls.Config(), (2, 5), 3, "mlp_sieve", seed=3)
    with pytest.raises(Killed):
        first.fit(toy(), budget, progress=kill_at(27, curve), resume=resume)
    assert resume.path.exists() and resume.resumed_step == 0

    extra: dict = {"curve": []}
    again = ResumeFile(tmp_path / "r.pt", extra=extra, every_s=0)
    second = cls(cls.Config(), (2, 5), 3, "mlp_sieve", seed=3)
    out = second.fit(toy(), budget, progress=lambda s, t, loss: extra["curve"].append(s), resume=again)
    assert again.resumed_step == 26
    assert extra["curve"] == list(range(1, 43))  # steps 1-26 from the file, 27-42 after it
    assert out["train/final_loss"] == expected["train/final_loss"]
    assert out["train/steps"] == expected["train/steps"]
    for (k, a), (_, b) in zip(whole.net.state_dict().items(), second.net.state_dict().items(), strict=True):
        assert torch.equal(a, b), k
    for k, v in whole.extra_state.items():
        assert (torch.equal(v, second.extra_state[k]) if isinstance(v, torch.Tensor)
                else v == second.extra_state[k])

    other = ResumeFile(tmp_path / "r.pt", every_s=0)
    third = cls(cls.Config(), (2, 5), 3, "mlp_sieve", seed=3)
    third.fit(toy(), Budget(name="smoke", epochs=5, batch_size=16, lr=1e-3), resume=other)
    assert other.resumed_step == 0  # another budget's file: trained from the start


def test_a_resume_file_of_other_data_or_another_model_is_not_used(tmp_path):
    cls = METHODS.get("mse")
    budget = Budget(name="smoke", epochs=7, batch_size=16, lr=1e-3)
    with pytest.raises(Killed):
        cls(cls.Config(), (2, 5), 3, "mlp_sieve", seed=3).fit(toy(), budget, progress=kill_at(27),
                                                                resume=ResumeFile(tmp_path / "r.pt",
                                                                                  every_s=0))
    data = toy()
    rebuilt = Dataset(data.name, data.obs, data.actions, "another-fingerprint")  # same size, other content
    for dataset, seed in ((rebuilt, 3), (data, 4)):
        resume = ResumeFile(tmp_path / "r.pt", every_s=1e9)
        cls(cls.Config(), (2, 5), 3, "mlp_sieve", seed=seed).fit(dataset, budget, resume=resume)
        assert resume.resumed_step == 0


def test_a_task_killed_mid_training_resumes_with_its_whole_curve(tmp_path, monkeypatch):
    """run_task keeps the resume file of a task that did not finish (the kill fails its jobs) and goes on
    from it the next time: the same final metrics and the same learning curve as an unbroken task, the
    step it went on from logged, and the file removed once every job finished."""
    monkeypatch.setenv("HARNESS_RESUME_EVERY_S", "0")
    jobs = gridworld_jobs((0.25, 0.5))
    plain = run_task(jobs, tmp_path / "plain")
    stage = tmp_path / "stage"
    killed = run_task(jobs, stage, progress=kill_at(30))
    assert [r.status for r in killed] == ["FAILED", "FAILED"]
    assert "killed at step 30" in killed[0].tags["failure_reason"]
    assert resume_path(stage, jobs[0]).exists()

    resumed = run_task(jobs, stage)
    assert [r.status for r in resumed] == ["FINISHED", "FINISHED"]
    assert not resume_path(stage, jobs[0]).exists()
    for a, b in zip(plain, resumed, strict=True):
        assert b.metrics["train/resumed_at_step"] > 20  # after both curve points
        assert a.metrics["learnt_p_right_o1"] == b.metrics["learnt_p_right_o1"]
        assert a.metrics["train/final_loss"] == b.metrics["train/final_loss"]
        assert a.series == b.series


class Died(BaseException):
    """Stands for the worker process dying mid-evaluation: not an Exception, so nothing records it."""


def die_in_the_second_evaluation(monkeypatch):
    """Make the process "die" (Died) in the second job evaluation of a task while ``dying.die`` is true;
    ``calls`` lists the staging folders of the job evaluations run."""
    import harness.job as job_module

    real = job_module.env_and_data
    calls = []

    def dying(name):
        env, data, validation = real(name)  # the env is cached between tasks: wrapped once
        if getattr(env.evaluate, "wrapped", False):
            return env, data, validation
        evaluate = env.evaluate

        def counted(policy, n, seed, out, *args, **kwargs):
            if out.name.endswith(job_module.PARTIAL):  # a job's evaluation (not a learning-curve point)
                calls.append(out.name)
                if len(calls) == 2 and dying.die:
                    raise Died
            return evaluate(policy, n, seed, out, *args, **kwargs)
        counted.wrapped = True
        monkeypatch.setattr(env, "evaluate", counted)
        return env, data, validation

    dying.die = True
    monkeypatch.setattr(job_module, "env_and_data", dying)
    return dying, calls


def test_a_task_that_died_after_one_evaluation_does_not_evaluate_it_again(tmp_path, monkeypatch):
    """A task's jobs are evaluated one after another and logged together, so a process that dies in its second
    evaluation leaves the first one sealed: the task run again takes that job's record from the staging
    directory (tagged evaluation_from_staging) and evaluates only the second, with the same metrics as an
    unbroken task."""
    import harness.job as job_module

    jobs = gridworld_jobs((0.25, 0.5))
    plain = run_task(jobs, tmp_path / "plain")
    dying, calls = die_in_the_second_evaluation(monkeypatch)
    stage = tmp_path / "stage"
    with pytest.raises(Died):
        run_task(jobs, stage)
    assert (stage / jobs[0].id / job_module.RECORD).exists()
    dying.die, calls[:] = False, []
    again = run_task(jobs, stage)
    assert calls == [f"{jobs[1].id}{job_module.PARTIAL}"]  # the second job only
    assert [r.status for r in again] == ["FINISHED", "FINISHED"]
    assert (again[0].tags["evaluation_from_staging"] == "true"
            and "evaluation_from_staging" not in again[1].tags)
    for a, b in zip(plain, again, strict=True):
        assert a.metrics["learnt_p_right_o1"] == b.metrics["learnt_p_right_o1"]
        assert a.series == b.series

    # a record whose config is not the job's is not used (the id alone would match)
    record = stage / jobs[0].id / job_module.RECORD
    saved = json.loads(record.read_text())
    record.write_text(json.dumps({**saved, "params": {**saved["params"], "seed": 99}}))
    assert job_module.sealed_record(stage, jobs[0]) is None
    record.write_text(json.dumps(saved))
    assert job_module.sealed_record(stage, jobs[0]) is not None

    # a job evaluated with another model (here: its sealed weights changed) is evaluated again
    (stage / jobs[0].id / "model.pt").write_bytes(b"another model")
    calls[:] = []
    third = run_task(jobs, stage)
    assert calls == [f"{jobs[0].id}{job_module.PARTIAL}"]  # the second job's sealed record still matches
    assert ("evaluation_from_staging" not in third[0].tags
            and third[1].tags["evaluation_from_staging"] == "true")
    assert third[0].metrics["learnt_p_right_o1"] == plain[0].metrics["learnt_p_right_o1"]


def test_a_training_stopped_in_one_sitting_goes_on_in_the_next_from_the_export(tmp_path, monkeypatch):
    """`harness export --resume` carries a stopped training's resume file and `harness import` puts it in
    another staging root: the grid there goes on from it (not from step 0) and ends as an unbroken task,
    while a report's import (no staging root) leaves the staging alone."""
    from harness.tracking import Tracker
    from harness.transfer import export_runs, import_runs

    monkeypatch.setenv("HARNESS_RESUME_EVERY_S", "0")
    jobs = gridworld_jobs((0.5,))
    plain = run_task(jobs, tmp_path / "plain")
    first = tmp_path / "sitting1"
    run_task(jobs, first / "staging", progress=kill_at(30))
    store = Tracker("sqlite:///" + str(first / "mlflow.db"))
    store.check()
    other = tmp_path / "elsewhere" / "_resume" / "claw__claw-v0__mse__mlp__default__s0__quick__abc.pt"
    other.parent.mkdir(parents=True)  # another suite's training: not this export's
    other.write_bytes(resume_path(first / "staging", jobs[0]).read_bytes())
    s = export_runs(store, tmp_path / "carried", suite=jobs[0].suite, budget="smoke",
                    resume_from=first / "staging")
    assert (s.runs, s.resumes) == (0, 1)
    manifest = json.loads((tmp_path / "carried" / "manifest.json").read_text())
    at = manifest["resume"][jobs[0].id]["step"]
    assert 20 < at < 30 and list(manifest["resume"]) == [jobs[0].id]
    assert export_runs(store, tmp_path / "none", suite="claw", resume_from=first / "staging").resumes == 0

    second = tmp_path / "sitting2"
    fresh = Tracker("sqlite:///" + str(second / "mlflow.db"))
    fresh.check()
    assert import_runs(fresh, tmp_path / "carried").resumed == 0  # as `harness report --from` reads it
    assert not (second / "staging").exists()
    s = import_runs(fresh, tmp_path / "carried", second / "staging")
    assert (s.resumed, s.resume_kept) == (1, 0)
    assert import_runs(fresh, tmp_path / "carried", second / "staging").resume_kept == 1  # as far on
    steps: list[int] = []
    resumed = run_task(jobs, second / "staging", progress=kill_at(-1, steps))
    assert [r.status for r in resumed] == ["FINISHED", "FINISHED"]
    assert min(steps) == at + 1 and resumed[0].metrics["train/resumed_at_step"] == at
    for a, b in zip(plain, resumed, strict=True):
        assert a.metrics["train/final_loss"] == b.metrics["train/final_loss"]
        assert a.series == b.series


def test_an_export_whose_resume_folder_holds_something_else_is_refused_before_any_import(tmp_path):
    from harness.tracking import Tracker
    from harness.transfer import TransferError, export_runs, import_runs

    store = Tracker("sqlite:///" + str(tmp_path / "mlflow.db"))
    store.check()
    export_runs(store, tmp_path / "carried")
    (tmp_path / "carried" / "resume").mkdir()
    (tmp_path / "carried" / "resume" / "notes.pt").write_bytes(b"not torch")
    with pytest.raises(TransferError, match=r"resume/notes.pt: not a resume file of a job of this harness"):
        import_runs(store, tmp_path / "carried", tmp_path / "staging")
    assert not (tmp_path / "staging").exists()


def test_a_task_stopped_between_its_evaluations_goes_on_in_the_next_sitting(tmp_path, monkeypatch):
    """A task stopped after its training and first evaluation: the export carries its resume file and the
    evaluated job's sealed folder, so the next sitting evaluates only the second job (no training step)."""
    import harness.job as job_module
    from harness.tracking import Tracker
    from harness.transfer import export_runs, import_runs

    jobs = gridworld_jobs(())
    plain = run_task(jobs, tmp_path / "plain")
    dying, calls = die_in_the_second_evaluation(monkeypatch)
    monkeypatch.setenv("HARNESS_RESUME_EVERY_S", "0")
    with pytest.raises(Died):
        run_task(jobs, tmp_path / "one" / "staging")
    store = Tracker("sqlite:///" + str(tmp_path / "one" / "mlflow.db"))
    store.check()
    export_runs(store, tmp_path / "carried", suite=jobs[0].suite, resume_from=tmp_path / "one" / "staging")
    manifest = json.loads((tmp_path / "carried" / "manifest.json").read_text())
    assert manifest["evaluated_before_the_stop"] == [jobs[0].id] and list(manifest["resume"]) == [jobs[0].id]

    fresh = Tracker("sqlite:///" + str(tmp_path / "two" / "mlflow.db"))
    fresh.check()
    import_runs(fresh, tmp_path / "carried", tmp_path / "two" / "staging")
    dying.die, calls[:] = False, []
    steps: list[int] = []
    again = run_task(jobs, tmp_path / "two" / "staging", progress=kill_at(-1, steps))
    assert calls == [f"{jobs[1].id}{job_module.PARTIAL}"]  # the second job's evaluation only
    assert again[1].metrics["train/resumed_at_step"] == 40 and steps == []  # its weights, no step again
    assert [r.status for r in again] == ["FINISHED", "FINISHED"]
    assert again[0].tags["evaluation_from_staging"] == "true"
    for a, b in zip(plain, again, strict=True):
        assert a.metrics["learnt_p_right_o1"] == b.metrics["learnt_p_right_o1"]


def test_a_resume_file_goes_with_its_folder_once_empty_and_is_written_if_it_went(tmp_path, monkeypatch):
    a = ResumeFile(tmp_path / "_resume" / "a.pt")
    b = ResumeFile(tmp_path / "_resume" / "b.pt")
    a.save({"n": 1}, {"step": 1})
    b.save({"n": 1}, {"step": 2})
    a.remove()
    assert (tmp_path / "_resume").is_dir()  # b's is still there
    b.remove()
    assert not (tmp_path / "_resume").exists()
    # the folder removed (by another task's remove) between save's mkdir and its write: written all the same
    real = torch.save
    calls = []

    def racing(obj, path):
        calls.append(path)
        if len(calls) == 1:
            (tmp_path / "_resume").rmdir()
        return real(obj, path)

    monkeypatch.setattr(torch, "save", racing)
    a.save({"n": 1}, {"step": 3})
    assert len(calls) == 2 and a.load({"n": 1})["step"] == 3
