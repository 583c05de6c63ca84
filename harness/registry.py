"""Name -> class registries for methods, environments and suites.

Built-in entries register themselves with a decorator when their package is
imported. Out-of-tree packages add entries through the entry-point groups
``harness.methods``, ``harness.envs`` and ``harness.suites``; those are read lazily,
only when a name is not found among the built-ins, or when everything is listed.
"""

from __future__ import annotations

import difflib
import importlib
from collections.abc import Callable, Iterator
from importlib.metadata import entry_points
from typing import Any, Generic, TypeVar

T = TypeVar("T")


class RegistryError(LookupError):
    """An unknown or duplicate name."""


class Registry(Generic[T]):
    def __init__(self, kind: str, group: str, builtin: str) -> None:
        self.kind = kind
        self.group = group
        self.builtin = builtin
        self._entries: dict[str, T] = {}
        self._builtins_loaded = False
        self._plugins_loaded = False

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
            self._entries[name] = obj
            try:
                obj.registry_name = name  # type: ignore[attr-defined]
            except (AttributeError, TypeError):
                pass
            return obj

        return deco

    def add(self, name: str, obj: T) -> T:
        return self.register(name)(obj)

    def _load_builtins(self) -> None:
        if not self._builtins_loaded:
            self._builtins_loaded = True
            importlib.import_module(self.builtin)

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
        names = self.names()
        close = difflib.get_close_matches(name, names, n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        return f"unknown {self.kind} {name!r}{hint}; valid {self.kind}s: {', '.join(names)}"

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


METHODS: Registry[Any] = Registry("method", "harness.methods", "methods")
ENVS: Registry[Any] = Registry("env", "harness.envs", "envs")
SUITES: Registry[Any] = Registry("suite", "harness.suites", "harness.suites")
