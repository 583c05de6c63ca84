"""``harness run --set SCOPE.FIELD=VALUE``: typed from the configs' own fields, applied where the field
exists, part of each job's config and id; a misspelt field, a bad value or a bad scope is one line."""

import json

import pytest

from harness.cli import main
from harness.overrides import OverrideError, parse_overrides
from harness.protocol import expand
from harness.registry import SUITES


def dry_run_json(capsys, *args):
    assert main(["run", "--suite", "claw", "--budget", "smoke", "--dry-run", "--json", *args]) == 0
    return {d["job_id"]: d for d in map(json.loads, capsys.readouterr().out.splitlines())}


def test_a_method_field_changes_the_jobs_that_have_it_and_their_ids(capsys):
    plain = dry_run_json(capsys)
    changed = dry_run_json(capsys, "--set", "method.n_timesteps=20")
    assert len(plain) == len(changed)
    diffusion = [d for d in changed.values() if "n_timesteps" in d["method_config"]]
    assert diffusion and all(d["method_config"]["n_timesteps"] == 20 for d in diffusion)
    assert not {d["job_id"] for d in diffusion} & set(plain)  # new configs, new ids
    untouched = {i for i, d in changed.items() if "n_timesteps" not in d["method_config"]}
    assert untouched and untouched <= set(plain)  # mse, kmeans, ... keep their jobs


def test_budget_fields_are_typed_by_the_budget(capsys):
    jobs = dry_run_json(capsys, "--set", "budget.lr=3e-4", "--set", "budget.eval_fractions=0.25,0.5",
                        "--set", "budget.max_steps=5")
    budgets = [d["budget"] for d in jobs.values()]
    assert all(b["lr"] == 3e-4 and b["eval_fractions"] == [0.25, 0.5] and b["max_steps"] == 5
               for b in budgets)


def test_the_command_line_wins_over_the_suites_own_overrides():
    # the claw's quick budget gives ebm_dfo 16 counter-examples (envs/claw/suite.py); --set wins
    sets = parse_overrides(["method.counter_examples=4"])
    (job, *_) = expand(SUITES.get("claw"), "quick", methods=["ebm_dfo"], sets=sets)
    assert job.method_config["counter_examples"] == 4


@pytest.mark.parametrize("arg, message", [
    ("method.n_timestep=20", ("unknown method field 'n_timestep' for the grid's methods (did you mean "
                              "'n_timesteps'?); valid method fields: ")),
    ("budget.lrr=1e-3", "unknown budget field 'lrr' for the budget (did you mean 'lr'?)"),
    ("method.n_timesteps=many", "n_timesteps of DiffusionConfig takes a value of type int, not 'many'"),
    ("method.schedule=square", "schedule"),  # the config's own check of its value
    ("budget.name=paper", "unknown budget field 'name'"),  # --budget picks the budget
    ("model.x=1", "unknown scope 'model'; valid scopes: method, budget"),
    ("method.n_timesteps", "expected SCOPE.FIELD=VALUE"),
])
def test_a_bad_override_is_one_line(capsys, arg, message):
    assert main(["run", "--suite", "claw", "--budget", "smoke", "--dry-run", "--set", arg]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("harness: error: ") and message in err


def test_a_field_no_selected_method_has_is_refused():
    with pytest.raises(OverrideError, match="unknown method field 'n_timesteps'"):
        expand(SUITES.get("claw"), "smoke", methods=["mse"], sets=parse_overrides(["method.n_timesteps=20"]))


def test_a_field_given_twice_is_refused():
    with pytest.raises(OverrideError, match="given twice"):
        parse_overrides(["budget.lr=1e-3", "budget.lr=1e-4"])
