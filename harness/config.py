"""Documented, typed config fields: every field carries a one-line help text.

The help text is what ``--help`` prints and what reports quote, so a config dataclass
is also its own command-line reference.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from typing import Any


def option(default: Any, help: str) -> Any:
    """A dataclass field with a default and a one-line help text."""
    if isinstance(default, (list, dict, set)):
        raise TypeError("mutable defaults are not allowed in frozen configs; use a tuple")
    return dataclasses.field(default=default, metadata={"help": help})


def to_dict(cfg: Any) -> dict[str, Any]:
    """A plain, JSON-able dict of a (nested) config dataclass."""
    out = dataclasses.asdict(cfg)
    return json.loads(json.dumps(out, default=_jsonable))


def _jsonable(x: Any) -> Any:
    if isinstance(x, (set, frozenset)):
        return sorted(x)
    if isinstance(x, tuple):
        return list(x)
    raise TypeError(f"not JSON-able in a config: {x!r}")


def replace_checked(cfg: Any, overrides: dict[str, Any], where: str) -> Any:
    """``dataclasses.replace`` that names the valid fields when one is unknown."""
    valid = {f.name for f in dataclasses.fields(cfg)}
    unknown = sorted(set(overrides) - valid)
    if unknown:
        raise ValueError(
            f"{where}: unknown field(s) {', '.join(unknown)} for {type(cfg).__name__}; "
            f"valid fields: {', '.join(sorted(valid))}"
        )
    return dataclasses.replace(cfg, **overrides)


def stable_hash(obj: Any, n: int = 8) -> str:
    """A short hash of a JSON-able object, independent of key order."""
    blob = json.dumps(obj, sort_keys=True, separators=(",", ":"), default=_jsonable)
    return hashlib.sha1(blob.encode()).hexdigest()[:n]
