"""The generic :class:`Registry` behind plants, controllers, estimators and engines.

Every kind of thing a user can add to simxval (a plant, a controller, an estimator, an engine) lives in a
:class:`Registry` with the same manners (Gymnasium's ``registration.py`` and fsspec's ``registry.py`` are the
models):

- an entry is an object or a lazy ``"module:attr"`` string, imported only when first asked for, so a missing
  optional package costs nothing until its entry is used and then fails with the install command;
- installed packages add entries through an entry-point group (``simxval.plants``, ``simxval.controllers``,
  ``simxval.estimators``, ``simxval.engines``), loaded once, never replacing a name registered in code;
- ``register(name, entry, *, overwrite=False)`` refuses a taken name unless asked, and refuses an entry of the
  wrong kind; ``unregister(name)`` raises for an unknown name and refuses a built-in one;
- an unknown name raises the kind's own error (a ``KeyError`` subclass) with a "did you mean" suggestion and
  the known names, in one line.

It belongs to no domain package (``simxval`` holds only what plants, controllers and the harness share), so
controllers and the harness use it without importing plants for it.
"""

from __future__ import annotations

import difflib
import importlib
from types import MappingProxyType
from typing import Any, Callable, Generic, Iterator, Mapping, TypeVar, Union

T = TypeVar("T")


class UnknownNameError(KeyError):
    """An unknown registry name. The message is the whole story (``KeyError`` would quote it)."""

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else ""


class Registry(Generic[T]):
    """Name -> object, with lazy ``"module:attr"`` entries and entry-point loading.

    Args:
        kind: what is registered, for messages (``"plant"``, ``"controller"``, ...).
        error: the kind's error class (raised for a bad registration or an entry that cannot be loaded).
        unknown_error: the kind's unknown-name class (a subclass of ``error`` and ``KeyError``).
        group: the entry-point group installed packages use, or None.
        accept: ``accept(name, entry)`` raises ``error`` unless ``entry`` (an object, not a string) is of this
            kind; called at registration and again on a lazy entry once it is imported.
        build: ``build(name, loaded) -> T`` turns what was registered (after import) into what ``get`` returns
            (for plants: a factory is called); default identity. Its result is cached.
        install_hints: name -> the ``pip install`` argument that provides a lazy entry's module.
    """

    def __init__(
        self,
        kind: str,
        *,
        error: type[Exception],
        unknown_error: type[Exception],
        group: str | None = None,
        accept: Callable[[str, Any], None] | None = None,
        build: Callable[[str, Any], T] | None = None,
        install_hints: Mapping[str, str] | None = None,
    ) -> None:
        self.kind = kind
        self.error = error
        self.unknown_error = unknown_error
        self.group = group
        self._accept = accept
        self._build = build
        self._install_hints = dict(install_hints or {})
        self._entries: dict[str, Any] = {}
        self._built: dict[str, T] = {}
        self._builtin: set[str] = set()
        self._entry_points_loaded = group is None

    # -- registration
    def register(self, name: str, entry: Union[T, str, Any], *, overwrite: bool = False, builtin: bool = False) -> None:
        """Add ``entry`` (an object of this kind or a lazy ``"module:attr"`` string) under ``name``.

        Raises the kind's error for an empty name, a malformed string, an entry of the wrong kind, or a
        taken name without ``overwrite=True``.
        """
        if not isinstance(name, str) or not name.strip():
            raise self.error(f"a {self.kind} name must be a non-empty string, got {name!r}")
        if isinstance(entry, str):
            module, sep, attr = entry.partition(":")
            if not (module and sep and attr):
                raise self.error(f"{self.kind} {name!r}: entry {entry!r} must look like 'module:attr'")
        elif self._accept is not None:
            self._accept(name, entry)
        if name in self._entries and not overwrite:
            raise self.error(f"a {self.kind} named {name!r} is already registered; pass overwrite=True to replace it")
        self._entries[name] = entry
        self._built.pop(name, None)
        if builtin:
            self._builtin.add(name)

    def unregister(self, name: str) -> None:
        """Remove ``name``; raises for an unknown name and for a built-in entry (replace those with
        ``register(..., overwrite=True)``)."""
        self._load_entry_points()
        if name not in self._entries:
            raise self._unknown(name)
        if name in self._builtin:
            raise self.error(
                f"{self.kind} {name!r} is built in and cannot be removed; register(..., overwrite=True) replaces it"
            )
        del self._entries[name]
        self._built.pop(name, None)

    # -- lookup
    def get(self, name: str) -> T:
        """The object registered as ``name``, importing and building it on first use."""
        if name in self._built:
            return self._built[name]
        self._load_entry_points()
        if not isinstance(name, str) or name not in self._entries:
            raise self._unknown(name)
        entry = self._entries[name]
        if isinstance(entry, str):
            entry = self._import(name, entry)
            if self._accept is not None:
                self._accept(name, entry)
        value = self._build(name, entry) if self._build is not None else entry
        self._built[name] = value
        return value

    def names(self) -> list[str]:
        """Sorted registered names."""
        self._load_entry_points()
        return sorted(self._entries)

    def view(self) -> Mapping[str, Any]:
        """A read-only view of the raw entries (objects, factories or lazy strings)."""
        self._load_entry_points()
        return MappingProxyType(self._entries)

    def resolved(self) -> Mapping[str, T]:
        """A live read-only mapping name -> built object (``mapping[name]`` is ``get(name)``)."""
        return _ResolvedView(self)

    def is_builtin(self, name: str) -> bool:
        return name in self._builtin

    def mark_builtin(self) -> None:
        """Mark every entry registered so far (not those from entry points) as built in."""
        self._builtin.update(self._entries)

    def __contains__(self, name: object) -> bool:
        self._load_entry_points()
        return name in self._entries

    def __iter__(self) -> Iterator[str]:
        return iter(self.names())

    def __len__(self) -> int:
        self._load_entry_points()
        return len(self._entries)

    def __repr__(self) -> str:
        return f"Registry({self.kind!r}: {', '.join(self.names())})"

    # -- internals
    def _unknown(self, name: Any) -> Exception:
        known = sorted(self._entries)
        close = difflib.get_close_matches(str(name), known, n=1, cutoff=0.6)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        return self.unknown_error(
            f"unknown {self.kind} {name!r}{hint}; known {self.kind}s: {', '.join(known) or '(none)'}"
        )

    def _import(self, name: str, entry: str) -> Any:
        module, _, attr = entry.partition(":")
        try:
            loaded: Any = importlib.import_module(module)
            for part in attr.split("."):
                loaded = getattr(loaded, part)
        except ImportError as exc:
            hint = self._install_hints.get(name)
            install = f"; pip install {hint}" if hint else ""
            raise self.error(f"{self.kind} {name!r} needs a package that is not installed ({exc}){install}") from None
        except AttributeError as exc:
            raise self.error(f"{self.kind} {name!r}: cannot load {entry!r} ({exc})") from None
        return loaded

    def _load_entry_points(self) -> None:
        if self._entry_points_loaded:
            return
        self._entry_points_loaded = True
        from importlib.metadata import entry_points

        for ep in entry_points(group=self.group):
            self._entries.setdefault(ep.name, ep.value)


class _ResolvedView(Mapping):
    def __init__(self, registry: Registry) -> None:
        self._registry = registry

    def __getitem__(self, name: str) -> Any:
        return self._registry.get(name)

    def __iter__(self) -> Iterator[str]:
        return iter(self._registry.names())

    def __len__(self) -> int:
        return len(self._registry)

    def __contains__(self, name: object) -> bool:
        return name in self._registry

    def __repr__(self) -> str:
        return f"{self._registry.kind}s({', '.join(self._registry.names())})"


def accept_class(error: type[Exception], kind: str) -> Callable[[str, Any], None]:
    """An ``accept`` hook for registries of classes (controllers, estimators, engines)."""

    def accept(name: str, entry: Any) -> None:
        if not isinstance(entry, type):
            raise error(
                f"{kind} {name!r}: register a class or a 'module:Class' string, got {type(entry).__name__} {entry!r}"
            )

    return accept
