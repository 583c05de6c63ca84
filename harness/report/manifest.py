"""Evaluation manifests: what must be the same for runs to sit side by side in a table or a claim.

A run's manifest is read from what it recorded: the env and its evaluation protocol and seed, the
dataset and its fingerprint, the budget and precision, the device, and the versions of the libraries a
number depends on. A method's own fields (its config, sampler, architecture, its budget overrides) are
not in it. A field a run did not record (an older run) is not compared.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from harness.tracking import RunRecord

#: manifest field -> where a run keeps it: "tag:<key>" or "param:<key>"
FIELDS = {
    "env": "tag:env", "eval_protocol": "tag:eval_protocol", "eval_seed": "tag:eval_seed",
    "dataset": "tag:dataset", "dataset_fingerprint": "tag:dataset_fingerprint", "budget": "tag:budget",
    "precision": "param:budget.precision", "device": "tag:device",
    **{f"version.{p}": f"tag:version.{p}" for p in ("torch", "numpy", "scipy", "scikit-learn", "pot",
                                                    "mujoco", "gymnasium", "gymnasium-robotics")},
}


def manifest(run: RunRecord) -> dict[str, str]:
    """The fields ``run`` recorded (those it did not are left out)."""
    out = {}
    for name, where in FIELDS.items():
        kind, key = where.split(":", 1)
        value = (run.tags if kind == "tag" else run.params).get(key)
        if value not in (None, ""):
            out[name] = value
    return out


@dataclass(frozen=True)
class Mixed:
    """A manifest field whose value differs between runs of one table."""

    field: str
    values: tuple[str, ...]

    def describe(self) -> str:
        return f"{self.field} differs: {', '.join(self.values)}"


def mixed_fields(runs: Sequence[RunRecord]) -> list[Mixed]:
    """The manifest fields on which the runs disagree, with their values."""
    seen: dict[str, set[str]] = {}
    for r in runs:
        for k, v in manifest(r).items():
            seen.setdefault(k, set()).add(v)
    return [Mixed(k, tuple(sorted(v))) for k, v in seen.items() if len(v) > 1]


def check_fields(allowed: Iterable[str]) -> list[str]:
    """``--allow-mixed`` names: each must be a manifest field."""
    bad = [f for f in allowed if f not in FIELDS]
    if bad:
        raise ValueError(f"--allow-mixed {', '.join(bad)}: not a manifest field; fields: {', '.join(FIELDS)}")
    return list(allowed)
