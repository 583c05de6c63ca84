"""Every registered suite under every budget: it expands, and everything it names exists."""

import pytest

from harness.protocol import expand
from harness.registry import ENVS, METHODS, REPORTS, SUITES
from harness.specs import parse_job_id

CASES = [(name, b.name) for name, suite in SUITES.items() for b in suite.budgets]


@pytest.mark.parametrize(("name", "budget"), CASES)
def test_suite_expands_to_registered_parts(name, budget):
    suite = SUITES.get(name)
    assert suite.name == name
    env = ENVS.get(suite.env)
    assert suite.feeds and all(callable(REPORTS.get(feed)) for feed in suite.feeds)
    jobs = expand(suite, budget)
    assert jobs
    for job in jobs:
        cls = METHODS.get(job.method)
        assert job.arch in cls.archs and job.encoder in cls.encoders
        assert job.env == suite.env and job.budget == budget
        assert parse_job_id(job.id).config_hash == job.config_hash
    assert env.registry_name == suite.env
