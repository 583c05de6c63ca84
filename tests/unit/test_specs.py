import pytest

from harness.protocol import ProtocolError, expand, job_from_id
from harness.registry import SUITES
from harness.specs import Budget, parse_job_id, parse_sampler, sampler_str


def test_job_ids_are_deterministic_readable_and_parse_back():
    suite = SUITES.get("claw")
    jobs = expand(suite, "quick")
    again = expand(suite, "quick")
    assert [j.id for j in jobs] == [j.id for j in again]
    job = next(j for j in jobs if j.method == "diffusion_bc" and j.arch == "mlp_sieve" and j.seed == 1)
    assert job.id.startswith("claw__claw-v0__diffusion_bc__mlp_sieve__default__s1__quick__")
    p = parse_job_id(job.id)
    assert (p.suite, p.env, p.method, p.arch, p.seed, p.budget, p.config_hash) == (
        "claw", "claw-v0", "diffusion_bc", "mlp_sieve", 1, "quick", job.config_hash)
    rebuilt = job_from_id(job.id)
    assert rebuilt == job and rebuilt.resolved() == job.resolved()


def test_config_hash_changes_with_the_config():
    suite = SUITES.get("claw")
    quick = expand(suite, "quick")[0]
    paper = expand(suite, "paper")[0]
    assert quick.config_hash != paper.config_hash


def test_a_changed_config_does_not_parse_back():
    job = expand(SUITES.get("claw"), "quick")[0]
    stale = job.id[:-8] + "00000000"
    with pytest.raises(ProtocolError, match="no longer matches"):
        job_from_id(stale)


def test_sampler_strings_round_trip():
    s = (("M", 8), ("w", 1.5))
    assert parse_sampler(sampler_str(s)) == s
    assert sampler_str(()) == "default" and parse_sampler("default") == ()


def test_bad_job_id_names_the_expected_form():
    with pytest.raises(ValueError, match="suite__env__method"):
        parse_job_id("claw__mse")


def test_budget_names_are_checked():
    with pytest.raises(ValueError, match="valid budgets: smoke, quick, long, paper"):
        Budget(name="huge")
    with pytest.raises(ValueError, match="valid budgets"):
        SUITES.get("claw").budget("huge")


def test_paper_budget_holds_the_papers_claw_hyperparameters():
    b = SUITES.get("claw").budget("paper")
    assert (b.epochs, b.batch_size, b.lr, b.lr_schedule, b.n_seeds) == (100, 32, 1e-4, "cosine", 3)


def test_budget_overrides_are_typed_changes():
    from harness.specs import Changes, GridEntry

    entry = GridEntry.of("ebm_dfo", ["mlp_sieve"], overrides={"noise": 0.5}, budget_overrides={
        "quick": Changes.of(method={"counter_examples": 8}, budget={"max_steps": 10}, sampler={"k": 1})})
    assert entry.overrides_for("quick") == ((("counter_examples", 8), ("noise", 0.5)), {"max_steps": 10})
    assert entry.overrides_for("paper") == ((("noise", 0.5),), {})
    assert entry.samplers_for("quick") == ((("k", 1),),) and entry.samplers_for("paper") == ((),)
    merged = Changes.of(budget={"lr": 1.0, "epochs": 2}) | Changes.of(budget={"lr": 3.0})
    assert dict(merged.budget) == {"lr": 3.0, "epochs": 2}
    with pytest.raises(TypeError, match=r"budget_overrides\['quick'\] must be a harness.specs.Changes"):
        GridEntry.of("mse", ["mlp_sieve"], budget_overrides={"quick": {"budget.lr": 1e-4}})
