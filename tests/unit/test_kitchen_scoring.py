"""Kitchen scores of a rollout set against the demonstrations, and the sub-sampled reference row."""

import dataclasses
import json

import numpy as np
import pytest

from envs.kitchen import dataset as kd
from envs.kitchen import scoring
from envs.kitchen.scoring import demo_completions, reference, score, subsample_scores
from harness.metrics import wasserstein_points
from tests.kitchen_files import FailingKitchenData


@pytest.fixture()
def data(tmp_path, monkeypatch):
    """5 hand-made demonstrations (40 steps each) with known task sequences, in a fresh data dir."""
    monkeypatch.setenv("HARNESS_DATA_DIR", str(tmp_path))
    rng = np.random.default_rng(0)
    seqs = np.array([[0, 1, 2, 3], [1, 0, 2, 3], [0, 1, 2, 3], [2, 0, 1, 3], [0, 1, 3, 2]], dtype=np.int8)
    steps = np.tile(np.array([5, 15, 25, 35], dtype=np.int32), (5, 1)) + np.arange(5, dtype=np.int32)[:, None]
    arrays = {"states": rng.normal(size=(200, 30)), "actions": rng.uniform(-1, 1, (200, 9)),
              "lengths": np.full(5, 40, dtype=np.int64), "sequences": seqs, "steps": steps,
              "reset_seeds": np.arange(5, dtype=np.int64)}
    return kd.write(tmp_path / "hand", arrays, {"name": "hand", "source": "test"})


def test_demonstrations_scored_against_themselves(data):
    all_idx = np.arange(5)
    m = score(data.states, demo_completions(data, all_idx), reference(data))
    assert m["tasks_mean"] == 4 and m["tasks_ge_4"] == 1 and m["tasks_ge_5"] == 0
    assert m["first/microwave"] == 0.6 and m["first/kettle"] == 0.2 and m["first/bottom burner"] == 0.2
    assert m["tasks_wasserstein"] == 0 and m["time_wasserstein"] == 0
    assert m["state_wasserstein"] == pytest.approx(0, abs=1e-6)
    assert m["coverage"] == 1.0 and m["density"] == pytest.approx(1.0, abs=0.3)


def test_rollouts_that_stop_early_and_drift(data):
    states = data.states[:100] + 0.5
    completions = [[("microwave", 9), ("kettle", 30)], []]
    m = score(states, completions, reference(data))
    assert m["tasks_mean"] == 1 and m["first/none"] == 0.5
    # half the rollouts did nothing (4 insertions from any demonstration); the other half did 2 tasks that
    # 80% of the demonstrations start with or contain in order (2 insertions)
    assert m["tasks_wasserstein"] == pytest.approx(0.5 * 4 + 0.5 * 2)
    assert {k for k in m if k.startswith("time_")} == {"time_wasserstein/1", "time_wasserstein/2"}
    assert m["state_wasserstein"] == pytest.approx(wasserstein_points(states, data.states))


def test_subsample_reference_is_cached_by_fingerprint(data, monkeypatch):
    first = subsample_scores(data, n=3, draws=2)
    assert len(first) == 2 and all(s["tasks_ge_4"] == 1 for s in first)
    assert first[0]["state_wasserstein"] > 0  # 3 of the 5 demonstrations
    saved = json.loads((kd.data_dir() / "hand" / "reference_scores.json").read_text())
    assert saved["key"]["fingerprint"] == data.fingerprint
    monkeypatch.setattr(scoring, "score", lambda *a: pytest.fail("recomputed a cached reference"))
    assert subsample_scores(data, n=3, draws=2) == first


def test_a_stopped_reference_row_goes_on_from_its_scored_draws(data, monkeypatch):
    """The exact reference row is minutes a draw at the full size: each draw is kept as it finishes, so a
    computation stopped part way (a sitting's end) scores only the draws it had not, with the same result."""
    def values(scores):  # the scores, their timings aside
        return [{k: v for k, v in s.items() if not k.startswith("metrics/")} for s in scores]

    whole = values(subsample_scores(data, n=3, draws=3, cache=False))
    real, calls = scoring._draw_score, []

    def stop_at_the_third(data_, idx, protocol):
        calls.append(idx.tolist())
        if len(calls) == 3:
            raise KeyboardInterrupt
        return real(data_, idx, protocol)

    monkeypatch.setattr(scoring, "_draw_score", stop_at_the_third)
    with pytest.raises(KeyboardInterrupt):
        subsample_scores(data, n=3, draws=3)
    folder = kd.data_dir() / "hand"
    assert not (folder / "reference_scores.json").exists()
    kept = json.loads((folder / "reference_scores.partial.json").read_text())
    assert sorted(kept["draws"]) == ["0", "1"] and kept["key"]["fingerprint"] == data.fingerprint

    calls.clear()
    monkeypatch.setattr(scoring, "_draw_score", lambda *a: calls.append(a[1].tolist()) or real(*a))
    resumed = subsample_scores(data, n=3, draws=3)
    assert values(resumed) == whole
    assert len(calls) == 1  # the third draw only
    assert resumed[:2] == [kept["draws"]["0"], kept["draws"]["1"]]  # the kept draws as they were
    assert not (folder / "reference_scores.partial.json").exists()
    assert json.loads((folder / "reference_scores.json").read_text())["scores"] == resumed
    # another key (more draws) does not take the kept draws of this one as its own
    (folder / "reference_scores.partial.json").write_text(json.dumps(kept))
    calls.clear()
    assert values(subsample_scores(data, n=3, draws=4)[:3]) == whole and len(calls) == 4


def test_a_failed_draw_in_a_worker_keeps_the_others(data):
    """With worker processes, a draw that fails stops the row: the draws that finished or were running are
    kept (draw 2 is the only one holding demonstration 0), and the next call scores the failed one only."""
    failing = FailingKitchenData(**{f.name: getattr(data, f.name) for f in dataclasses.fields(data)},
                                 fail_on=frozenset({0}))
    with pytest.raises(RuntimeError, match="demonstration 0 fails on purpose"):
        subsample_scores(failing, n=3, draws=3, workers=2)
    kept = json.loads((kd.data_dir() / "hand" / "reference_scores.partial.json").read_text())
    assert sorted(kept["draws"]) == ["0", "1"]
    scores = subsample_scores(data, n=3, draws=3, workers=2)
    assert scores[:2] == [kept["draws"]["0"], kept["draws"]["1"]]
    assert scores[2]["tasks_ge_4"] == 1
    assert not (kd.data_dir() / "hand" / "reference_scores.partial.json").exists()


def test_an_exact_score_also_keeps_the_subsample_protocols_values(data):
    """A run scored exactly at birth keeps the subsample protocol's values too (``<metric>_subsample``), which
    a table of runs not all exact yet shows (``harness.rescore.one_protocol``)."""
    rng = np.random.default_rng(1)
    states = data.states[rng.integers(0, 200, 2500)] + rng.normal(0, 0.3, (2500, 30))  # > 2000: a subsample
    exact = score(states, [[]], reference(data), "exact")
    sub = score(states, [[]], reference(data), "subsample")
    assert exact["state_wasserstein_exact"] == 1 and sub["state_wasserstein_exact"] == 0
    assert exact["state_wasserstein_subsample"] == sub["state_wasserstein"] != exact["state_wasserstein"]
    assert exact["state_wasserstein_sd_subsample"] == sub["state_wasserstein_sd"] > 0
    assert exact["state_wasserstein"] == pytest.approx(wasserstein_points(states, data.states))
    assert not any(k.endswith("_subsample") for k in sub)


def test_reference_draws_scored_in_worker_processes_equal_those_scored_here(data):
    """The exact reference row's draws (minutes each at the full size) are scored one per core: the same
    scores, in draw order, as in this process (the timings aside)."""
    here = subsample_scores(data, n=3, draws=3, cache=False, protocol="exact", workers=1)
    pooled = subsample_scores(data, n=3, draws=3, cache=False, protocol="exact", workers=2)
    values = [{k: v for k, v in s.items() if not k.startswith("metrics/")} for s in (*here, *pooled)]
    assert values[:3] == values[3:]
    assert len({v["state_wasserstein"] for v in values[:3]}) == 3  # three different draws


def test_a_plan_prices_the_exact_state_w_by_the_reference_draws_cached(data, monkeypatch):
    """Under the exact protocol a kitchen plan prices each final evaluation's exact state Wasserstein by the
    median time of the reference row's cached draws (a draw: 100 demonstrations, here all 5; a final
    evaluation of 100 rollouts costs 100 / 5 draws), and the row by its draws still to score."""
    from envs.kitchen.env import KitchenEnv

    env = KitchenEnv()
    env._data = data
    monkeypatch.setenv("HARNESS_STATE_W", "subsample")
    assert env.planned_scoring(100) is None  # the subsample protocol: seconds, in the timed rollouts
    monkeypatch.setenv("HARNESS_STATE_W", "exact")
    unknown = env.planned_scoring(100)
    assert unknown.final_s is None and unknown.once_s is None and "not measured" in unknown.how
    assert "the exact reference row of hand (" in unknown.once

    times = iter([300.0, 100.0, 200.0])

    def timed(data_, idx, protocol):
        assert protocol == "exact"
        t = next(times, None)
        if t is None:
            raise KeyboardInterrupt
        return {"metrics/state_wasserstein_seconds": t}

    monkeypatch.setattr(scoring, "_draw_score", timed)
    with pytest.raises(KeyboardInterrupt):
        subsample_scores(data, protocol="exact")
    three = env.planned_scoring(100)
    assert three.final_s == pytest.approx(200.0 * 100 / 5)  # the median draw, per demonstration
    assert three.once_s == pytest.approx(2 * 200.0) and "3 of 5 reference draws" in three.how
    assert env.planned_scoring(10).final_s == pytest.approx(three.final_s / 10)

    times = iter([1.0, 1.0])
    subsample_scores(data, protocol="exact")  # the row completed: nothing left to score once
    whole = env.planned_scoring(100)
    assert whole.once_s == 0 and whole.final_s == pytest.approx(100.0 * 100 / 5)  # the median of 5
