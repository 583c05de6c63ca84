"""Kitchen scores of a rollout set against the demonstrations, and the sub-sampled reference row."""

import json

import numpy as np
import pytest

from envs.kitchen import dataset as kd
from envs.kitchen import scoring
from envs.kitchen.scoring import demo_completions, reference, score, subsample_scores
from harness.metrics import wasserstein_points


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
