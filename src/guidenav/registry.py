"""One registry pattern for every pluggable part: a backend is a class with a dataclass of defaults.

A backend class registers itself with its defaults and a one-line summary::

    @DESCRIPTORS.register(ThumbnailConfig, "patch-normalised grayscale thumbnail")
    class ThumbnailDescriptor:
        def __init__(self, config: ThumbnailConfig) -> None: ...

Its name is written once. In a backend package (``Registry(role, package=...)``) it is the file's
name, as in hloc's extractors: ``perception/descriptors/thumbnail.py`` is the backend
``thumbnail``, imported only when that name is asked for (so teaching with the thumbnail
default never pays torch's import), and adding a backend is adding one file. Families that
live together in one module (the filter modes, the keyframe selectors) pass ``name=``.
``register`` sets the class's ``name`` attribute, which the map file records.

A config hash of (name, resolved config) goes into the map file, so that a map is never
localised against descriptors computed differently.
"""

from __future__ import annotations

import dataclasses
import hashlib
import importlib
import importlib.util
import json
import pkgutil
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Generic, TypeVar

from guidenav.errors import GuideNavError

if TYPE_CHECKING:
    from guidenav.config import Choice

T = TypeVar("T")


@dataclass(frozen=True)
class NoSettings:
    """The settings of a backend that has none."""


@dataclass(frozen=True)
class Entry(Generic[T]):
    name: str
    factory: Callable[[Any], T]
    config_cls: type
    summary: str


class Registry(Generic[T]):
    """Named backends of one role, each with a dataclass of defaults; see the module docstring."""

    def __init__(self, role: str, package: str | None = None) -> None:
        self.role = role
        self.package = package
        self._entries: dict[str, Entry[T]] = {}
        # modules of the package that cannot be imported here (a missing optional extra) -> why
        self.unavailable: dict[str, str] = {}

    def register(self, config_cls: type, summary: str, name: str | None = None) -> Callable[[type], type]:
        def wrap(backend: type) -> type:
            key = name or backend.__module__.rsplit(".", 1)[-1]
            known = self._entries.get(key)
            if known is not None and known.factory is not backend:
                raise ValueError(f"{self.role} backend {key!r} registered twice")
            self._entries[key] = Entry(key, backend, config_cls, summary)
            backend.name = key  # type: ignore[attr-defined]
            return backend

        return wrap

    def _import(self, module_name: str) -> None:
        """Import ``package.module_name``; a module that cannot load here is recorded, not raised.

        Any exception counts: an optional package that is installed but broken (a binding whose
        C library will not load raises its own exception type) must not take the CLI down with
        it. Helper modules of a package start with ``_`` and are never imported as backends.
        """
        if self.package is None or not module_name.isidentifier() or module_name.startswith("_"):
            return
        module = f"{self.package}.{module_name}"
        try:
            if importlib.util.find_spec(module) is None:
                return
            importlib.import_module(module)
        except Exception as exc:  # noqa: BLE001 - see the docstring
            self.unavailable[module_name] = str(exc).splitlines()[0] if str(exc) else type(exc).__name__

    def load_all(self) -> None:
        """Import every module of the package, so that every backend is registered and listable."""
        if self.package is None:
            return
        package = importlib.import_module(self.package)
        for info in pkgutil.iter_modules(package.__path__):
            if not info.name.startswith("_") and info.name not in self._entries:
                self._import(info.name)

    def names(self) -> list[str]:
        """Every backend of the role, registered or present but unavailable here."""
        self.load_all()
        return sorted(set(self._entries) | set(self.unavailable))

    def entries(self) -> list[Entry[T]]:
        """The backends that can run here, by name (``unavailable`` says why the others cannot)."""
        self.load_all()
        return [self._entries[name] for name in sorted(self._entries)]

    def registered(self) -> list[Entry[T]]:
        """The backends registered so far, in the order they registered (nothing is imported)."""
        return list(self._entries.values())

    def entry(self, name: str, where: str | None = None) -> Entry[T]:
        if name not in self._entries:
            self._import(name)
        if name in self._entries:
            return self._entries[name]
        at = f"{where}: " if where else ""
        if name in self.unavailable:
            raise GuideNavError(f"{at}{self.role} {name!r} is not available: {self.unavailable[name]}")
        raise GuideNavError(f"{at}unknown {self.role} {name!r}; choose one of: {', '.join(self.names())}")

    def make_config(
        self, name: str, overrides: dict[str, Any] | None = None, where: str | None = None
    ) -> Any:
        """The backend's dataclass of settings, from its defaults and ``overrides`` (checked)."""
        from guidenav.config import dataclass_from_dict

        config_cls = self.entry(name, where).config_cls
        return dataclass_from_dict(config_cls, overrides or {}, where=where or f"{self.role} {name}")

    def create(self, name: str, overrides: dict[str, Any] | None = None) -> T:
        return self.entry(name).factory(self.make_config(name, overrides))

    def build(self, chosen: Choice) -> T:
        """The backend a settings field chose (``config.Choice``: its name and settings)."""
        return self.create(chosen.name, chosen.settings)


def config_hash(name: str, config: Any) -> str:
    """Stable short hash of a backend name and its resolved configuration."""
    payload = {
        "name": name,
        "config": dataclasses.asdict(config) if dataclasses.is_dataclass(config) else config,
    }
    blob = json.dumps(payload, sort_keys=True, default=str).encode()
    return hashlib.sha256(blob).hexdigest()[:16]
