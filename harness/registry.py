"""Name -> object registries: methods, environments, suites, report tables.

Built-in entries register themselves with a decorator when their module is imported; the
core never imports them by name. A registry knows only which built-in packages to scan:
``methods`` (every module of it) and ``envs`` (one folder per environment, whose ``env.py``,
``suite.py`` and ``report.py`` register its envs, suites and tables). Out-of-tree packages
add entries through the entry-point groups ``harness.methods``, ``harness.envs``,
``harness.suites`` and ``harness.reports``; those are read lazily, only when a name is not
found among the built-ins, or when everything is listed.

What registers is checked when it registers (a suite's tables must exist, an env must be an
``harness.api.Env``, a method must have what the core calls), so a typo fails in one line at
start-up, never inside a worker after training.
"""

from __future__ import annotations

import difflib
import importlib
import importlib.util
import pkgutil
from collections.abc import Callable, Iterator, Sequence
from importlib.metadata import entry_points
from typing import Any, Generic, TypeVar

T = TypeVar("T")

#: the packages shipped with the harness that plug into the registries (plug-in loading, not a dependency)
BUILTIN_METHODS = "methods"
BUILTIN_ENVS = "envs"


class RegistryError(LookupError):
    """An unknown, duplicate or malformed entry."""


def did_you_mean(kind: str, name: str, valid: Sequence[str], where: str = "") -> str:
    """One line for an unknown name: the closest valid one, then all of them."""
    close = difflib.get_close_matches(name, list(valid), n=1)
    hint = f" (did you mean {close[0]!r}?)" if close else ""
    return (f"unknown {kind} {name!r}{f' for {where}' if where else ''}{hint}; valid {kind}s: "
            f"{', '.join(valid)}")


class Registry(Generic[T]):
    """Entries of one kind.

    ``builtin`` is a package to import on first use; with ``module``, its sub-packages are
    scanned instead and ``<package>.<sub>.<module>`` imported where it exists (``envs.kitchen.suite``).
    ``check(name, obj)`` runs at registration and raises ``RegistryError`` for what cannot work.
    """

    def __init__(self, kind: str, group: str, builtin: str, module: str = "",
                 check: Callable[[str, T], None] | None = None) -> None:
        self.kind = kind
        self.group = group
        self.builtin = builtin
        self.module = module
        self.check = check
        self._entries: dict[str, T] = {}
        self._builtins_loaded = False
        self._loaded = False
        self._load_error: Exception | None = None
        self._plugins_loaded = False
        #: checks of other registries' entries that wait until this one has loaded its built-ins
        self._after_load: list[Callable[[], None]] = []

    def register(self, name: str) -> Callable[[T], T]:
        """Decorator: register ``obj`` under ``name`` and return it unchanged."""
        if not name or "__" in name or any(c.isspace() for c in name):
            raise RegistryError(f"invalid {self.kind} name {name!r}: no spaces or double underscores")

        def deco(obj: T) -> T:
            if name in self._entries and self._entries[name] is not obj:
                raise RegistryError(
                    f"duplicate {self.kind} name {name!r}: already registered by "
                    f"{_where(self._entries[name])}, again by {_where(obj)}"
                )
            if self.check is not None:
                self.check(name, obj)
            self._entries[name] = obj
            try:
                obj.registry_name = name  # type: ignore[attr-defined]
            except (AttributeError, TypeError):
                pass
            return obj

        return deco

    def add(self, name: str, obj: T) -> T:
        return self.register(name)(obj)

    @property
    def loading(self) -> bool:
        """True while the built-ins are being imported (an entry may not be registered yet)."""
        return self._builtins_loaded and not self._loaded

    def after_load(self, check: Callable[[], None]) -> None:
        """Run ``check`` once the built-ins have loaded (now, if they have)."""
        if self.loading:
            self._after_load.append(check)
        else:
            check()

    def _load_builtins(self) -> None:
        if self._load_error is not None:
            raise self._load_error  # a built-in failed to import: every later lookup says why, not "unknown"
        if self._builtins_loaded:
            return
        self._builtins_loaded = True  # set first: a module being imported may look names up again
        try:
            package = importlib.import_module(self.builtin)
            if self.module:
                for info in sorted(pkgutil.iter_modules(package.__path__), key=lambda i: i.name):
                    name = f"{self.builtin}.{info.name}.{self.module}"
                    if info.ispkg and importlib.util.find_spec(name) is not None:
                        importlib.import_module(name)
        except Exception as e:
            self._load_error, self._loaded = e, True
            self._after_load.clear()
            raise
        self._loaded = True
        pending, self._after_load = self._after_load, []
        for check in pending:
            check()

    def _load_plugins(self) -> None:
        if self._plugins_loaded:
            return
        self._plugins_loaded = True
        for ep in entry_points(group=self.group):
            if ep.name in self._entries:
                continue
            obj = ep.load()
            # An entry point may name a module (whose import registers) or the object itself.
            if ep.name not in self._entries and not isinstance(obj, type(importlib)):
                self.add(ep.name, obj)

    def get(self, name: str) -> T:
        self._load_builtins()
        if name not in self._entries:
            self._load_plugins()
        if name not in self._entries:
            raise RegistryError(self.unknown_message(name))
        return self._entries[name]

    def unknown_message(self, name: str) -> str:
        return did_you_mean(self.kind, name, self.names())

    def names(self) -> list[str]:
        self._load_builtins()
        self._load_plugins()
        return sorted(self._entries)

    def items(self) -> Iterator[tuple[str, T]]:
        for n in self.names():
            yield n, self._entries[n]

    def __contains__(self, name: object) -> bool:
        try:
            self.get(str(name))
        except RegistryError:
            return False
        return True


def _where(obj: Any) -> str:
    return f"{getattr(obj, '__module__', '?')}.{getattr(obj, '__qualname__', repr(obj))}"


def _check_method(name: str, obj: Any) -> None:
    from harness.api import METHOD_ATTRIBUTES

    missing = [a for a in METHOD_ATTRIBUTES if not hasattr(obj, a)]
    if missing:
        raise RegistryError(f"method {name!r} ({_where(obj)}) lacks {', '.join(missing)} "
                            "(see harness.api.MethodClass)")


def _check_env(name: str, obj: Any) -> None:
    import dataclasses

    from harness.api import ACTION_KINDS, DataBuilder, Env

    if not (isinstance(obj, type) and issubclass(obj, Env)):
        raise RegistryError(f"env {name!r} ({_where(obj)}) is not a subclass of harness.api.Env")
    bad = [k for k in obj.action_kinds if k not in ACTION_KINDS]
    if bad:
        raise RegistryError(f"env {name!r}: action_kinds {bad} unknown; valid kinds: "
                            f"{', '.join(ACTION_KINDS)}")
    builder = obj.data_builder
    if builder is None:
        return
    if not (isinstance(builder, type) and issubclass(builder, DataBuilder)):
        raise RegistryError(f"env {name!r}: data_builder {_where(builder)} is not a harness.api.DataBuilder")
    if "json" in {f.name for f in dataclasses.fields(builder.Config)}:
        raise RegistryError(f"env {name!r}: data builder {builder.name!r} has a field 'json', which "
                            "`harness data` adds itself")


def _check_suite(name: str, obj: Any) -> None:
    from harness.specs import Suite

    if not isinstance(obj, Suite):
        raise RegistryError(f"suite {name!r} ({_where(obj)}) is not a harness.specs.Suite")
    if obj.name != name:
        raise RegistryError(f"suite registered as {name!r} is named {obj.name!r}")

    def check_feeds() -> None:
        for feed in obj.feeds:
            if feed not in REPORTS:
                raise RegistryError(f"suite {name!r} feeds {REPORTS.unknown_message(feed)}")

    # a report module may import its env's suite module: its tables are checked once all have registered
    REPORTS.after_load(check_feeds)


def _check_report(name: str, obj: Any) -> None:
    if not callable(obj):
        raise RegistryError(f"report {name!r} ({_where(obj)}) is not callable: a report is "
                            "fn(harness.report.Context) -> list[harness.report.Item]")


METHODS: Registry[Any] = Registry("method", "harness.methods", BUILTIN_METHODS, check=_check_method)
ENVS: Registry[Any] = Registry("env", "harness.envs", BUILTIN_ENVS, module="env", check=_check_env)
SUITES: Registry[Any] = Registry("suite", "harness.suites", BUILTIN_ENVS, module="suite", check=_check_suite)
REPORTS: Registry[Any] = Registry("report", "harness.reports", BUILTIN_ENVS, module="report",
                                  check=_check_report)
