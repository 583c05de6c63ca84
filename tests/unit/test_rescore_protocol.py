"""A table never mixes the exact state Wasserstein with the subsample protocol: runs rescored before the rest
of their table show their values before the rescore until every run is exact
(``harness.rescore.one_protocol``)."""

from envs.kitchen.env import KitchenEnv
from envs.kitchen.report import state_w_note
from harness.report.manifest import mixed_fields
from harness.rescore import one_protocol
from harness.tracking import RunRecord


def _run(rid: str, value: float, exact: bool, before: float | None = None) -> RunRecord:
    metrics = {"state_wasserstein": value, "state_wasserstein_exact": float(exact), "tasks_ge_4": 0.5}
    tags = {"job_id": rid, "eval_protocol": f"state_w={'exact' if exact else 'subsample'}"}
    if before is not None:
        tags["eval_protocol_before_rescore"] = "state_w=subsample"
        metrics |= {"state_wasserstein_before_rescore": before, "state_wasserstein_sd_before_rescore": 0.02,
                    "state_wasserstein_sd": 0.0}
        tags["rescored"] = "2026-12-17: state_wasserstein"
    return RunRecord(rid, "kitchen", "FINISHED", {}, metrics, tags)


def test_partly_rescored_runs_show_their_values_before_until_all_are_exact():
    partly = [_run("a", 0.40, True, before=0.46), _run("b", 0.78, False)]
    shown = one_protocol(partly, KitchenEnv.rescorable)
    assert [r.metrics["state_wasserstein"] for r in shown] == [0.46, 0.78]
    assert shown[0].metrics["state_wasserstein_sd"] == 0.02 and shown[0].metrics["tasks_ge_4"] == 0.5
    assert partly[0].metrics["state_wasserstein"] == 0.40  # the store's records are not changed
    assert not mixed_fields(shown) and mixed_fields(partly)  # the table is not refused as mixed
    protocol, note = state_w_note(shown)
    assert protocol == "subsample" and "2 of 2 runs" in note and "1 is rescored already" in note
    done = [_run("a", 0.40, True, before=0.46), _run("b", 0.70, True, before=0.78)]
    assert one_protocol(done, KitchenEnv.rescorable) == done
    assert state_w_note(one_protocol(done, KitchenEnv.rescorable))[0] == "exact"


def test_a_run_rescored_without_its_earlier_protocol_tag_is_not_compared_on_it():
    old = _run("a", 0.40, True, before=0.46)
    del old.tags["eval_protocol_before_rescore"]  # rescored before the tag was kept
    shown = one_protocol([old, _run("b", 0.78, False)], KitchenEnv.rescorable)
    assert "eval_protocol" not in shown[0].tags and not mixed_fields(shown)


def test_a_run_scored_exactly_at_birth_shows_its_subsample_values_until_all_are_exact():
    born = _run("a", 0.40, True)
    born.metrics |= {"state_wasserstein_subsample": 0.47, "state_wasserstein_sd_subsample": 0.01,
                     "state_wasserstein_sd": 0.0}
    partly = [born, _run("b", 0.78, False), _run("c", 0.39, True, before=0.45)]
    shown = one_protocol(partly, KitchenEnv.rescorable)
    assert [r.metrics["state_wasserstein"] for r in shown] == [0.47, 0.78, 0.45]
    assert shown[0].metrics["state_wasserstein_sd"] == 0.01 and "eval_protocol" not in shown[0].tags
    assert not mixed_fields(shown) and mixed_fields(partly)
    protocol, note = state_w_note(shown)
    assert protocol == "subsample" and "3 of 3 runs" in note
    assert "1 is rescored already and 1 was scored exactly at birth" in note
    alone = _run("d", 0.41, True)  # exact, with no value by the earlier protocol: shown as it is (and mixed)
    assert one_protocol([alone, _run("b", 0.78, False)], KitchenEnv.rescorable)[0] == alone
    assert one_protocol([born, _run("e", 0.39, True)], KitchenEnv.rescorable) == [born, _run("e", 0.39, True)]
