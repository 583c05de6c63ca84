"""Command-line overrides of a grid's fields:
``harness run --set method.FIELD=VALUE --set budget.FIELD=VALUE``.

A ``method.`` field applies to every job whose method's config has that field (``method.n_timesteps`` to the
diffusion methods of a grid, not to mse), a ``budget.`` field to every job. A value is parsed by the field's
declared type (int, float, str, bool, an optional, or a comma-separated tuple), so an override is validated
like the field itself and lands in the job's resolved config, and with it in its id.
"""

from __future__ import annotations

import dataclasses
import functools
import types
import typing
from collections.abc import Iterable, Sequence
from typing import Any

SCOPES = ("method", "budget")
#: budget fields a ``--set`` may not change: the budget's name is its identity (``--budget`` picks it)
FIXED_BUDGET_FIELDS = ("name",)


class OverrideError(ValueError):
    """A ``--set`` that cannot apply: its syntax, scope, field or value."""


@dataclasses.dataclass(frozen=True)
class Override:
    """One ``--set SCOPE.FIELD=VALUE``, its value still text until a config types it."""

    scope: str
    field: str
    text: str

    def __str__(self) -> str:
        return f"--set {self.scope}.{self.field}={self.text}"


def parse_overrides(texts: Iterable[str]) -> tuple[Override, ...]:
    """The ``--set`` arguments, syntax and scope checked; a field set twice is an error."""
    out: dict[tuple[str, str], Override] = {}
    for text in texts:
        key, eq, value = text.partition("=")
        scope, dot, field = key.strip().partition(".")
        if not eq or not dot or not field:
            raise OverrideError(f"--set {text!r}: expected SCOPE.FIELD=VALUE with SCOPE one of "
                                f"{', '.join(SCOPES)} (e.g. --set method.n_timesteps=20 --set "
                                "budget.lr=1e-4)")
        if scope not in SCOPES:
            raise OverrideError(f"--set {text!r}: unknown scope {scope!r}; valid scopes: {', '.join(SCOPES)}")
        if (scope, field) in out:
            raise OverrideError(f"--set {scope}.{field} is given twice")
        out[scope, field] = Override(scope, field, value.strip())
    return tuple(out.values())


@functools.cache
def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _typed(tp: Any, text: str) -> Any:
    """``text`` as a value of type ``tp``; ValueError when it is not one."""
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        if text.lower() == "none" and type(None) in args:
            return None
        (inner,) = [a for a in args if a is not type(None)]
        return _typed(inner, text)
    if origin is tuple:
        element = args[0] if args else str
        return tuple(_typed(element, part.strip()) for part in text.split(",") if part.strip())
    if tp is bool:
        if text.lower() in ("true", "1", "yes"):
            return True
        if text.lower() in ("false", "0", "no"):
            return False
        raise ValueError(text)
    if tp in (int, float, str):
        return tp(text)
    raise ValueError(f"type {tp} cannot be set from the command line")


def _type_name(tp: Any) -> str:
    if typing.get_origin(tp) is not None:  # tuple[float, ...], int | None
        return str(tp).replace("typing.", "")
    return getattr(tp, "__name__", None) or str(tp)


def typed_value(cls: type, override: Override) -> Any:
    """The override's value typed by ``cls``'s field of its name (which must exist)."""
    tp = _hints(cls)[override.field]
    try:
        return _typed(tp, override.text)
    except ValueError:
        raise OverrideError(f"{override}: {override.field} of {cls.__name__} takes a value of type "
                            f"{_type_name(tp)}, not {override.text!r}") from None


def _field_names(cls: type) -> list[str]:
    return [f.name for f in dataclasses.fields(cls)]


def check_overrides(overrides: Sequence[Override], method_configs: Sequence[type], budget_cls: type) -> None:
    """Every override names a field that applies somewhere: a ``method.`` field of at least one of the grid's
    method configs, a ``budget.`` field of the budget; an unknown one is one line with "did you mean"."""
    from harness.registry import did_you_mean

    method_fields = sorted({name for cls in method_configs for name in _field_names(cls)})
    budget_fields = [n for n in _field_names(budget_cls) if n not in FIXED_BUDGET_FIELDS]
    for o in overrides:
        valid = method_fields if o.scope == "method" else budget_fields
        if o.field not in valid:
            where = "the grid's methods" if o.scope == "method" else "the budget"
            raise OverrideError(f"{o}: " + did_you_mean(f"{o.scope} field", o.field, valid, where))
        for cls in method_configs if o.scope == "method" else (budget_cls,):
            if o.field in _field_names(cls):
                typed_value(cls, o)


def changes_for(overrides: Sequence[Override], scope: str, cls: type) -> dict[str, Any]:
    """The typed field changes the overrides of ``scope`` make to a config of class ``cls`` (the fields it
    does not have are left out)."""
    names = set(_field_names(cls))
    return {o.field: typed_value(cls, o) for o in overrides if o.scope == scope and o.field in names}


def applying_to(overrides: Sequence[Override], method_configs: Sequence[type]) -> tuple[Override, ...]:
    """The overrides that apply to a grid of these method configs: every budget one, and the method ones some
    config has (for a suite whose models another grid loads: it need not have every field the first has)."""
    names = {name for cls in method_configs for name in _field_names(cls)}
    return tuple(o for o in overrides if o.scope == "budget" or o.field in names)
