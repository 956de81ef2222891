"""Mutation harness for tests of real-time graphs, whose nodes run in processes of their
own: with this folder on PYTHONPATH, every Python process imports it at start, and each
``module:Class.method`` named in ``HYDRO_MUTATIONS`` (comma separated) does nothing in a
process that imports that module (when it does: no process imports more than it would).

A method that does not exist raises at the module's import, so a mutation never silently
misses."""

from __future__ import annotations

import importlib.abc
import importlib.machinery
import os
import sys
from collections import defaultdict
from types import ModuleType
from typing import Any


def _nothing(*args: Any, **kwargs: Any) -> None:
    del args, kwargs


def _mutations(names: str) -> dict[str, list[str]]:
    """module -> the dotted attributes to take out there."""
    out: dict[str, list[str]] = defaultdict(list)
    for name in filter(None, (n.strip() for n in names.split(","))):
        module, _, path = name.partition(":")
        out[module].append(path)
    return dict(out)


def _take_out(module: ModuleType, paths: list[str]) -> None:
    for path in paths:
        owner_path, _, attr = path.rpartition(".")
        owner: Any = module
        for part in filter(None, owner_path.split(".")):
            owner = getattr(owner, part)
        getattr(owner, attr)  # it exists
        setattr(owner, attr, _nothing)


class _Loader(importlib.abc.Loader):
    """The module's own loader, then the mutations."""

    def __init__(self, inner: importlib.abc.Loader, paths: list[str]) -> None:
        self.inner, self.paths = inner, paths

    def create_module(self, spec: importlib.machinery.ModuleSpec) -> ModuleType | None:
        return self.inner.create_module(spec)

    def exec_module(self, module: ModuleType) -> None:
        self.inner.exec_module(module)
        _take_out(module, self.paths)


class _Finder(importlib.abc.MetaPathFinder):
    def __init__(self, pending: dict[str, list[str]]) -> None:
        self.pending = pending

    def find_spec(self, name: str, path: Any, target: Any = None) -> Any:
        if name not in self.pending:
            return None
        for finder in sys.meta_path:
            if finder is self or not hasattr(finder, "find_spec"):
                continue
            spec = finder.find_spec(name, path, target)
            if spec is not None and spec.loader is not None:
                spec.loader = _Loader(spec.loader, self.pending.pop(name))
                return spec
        return None


_pending = _mutations(os.environ.get("HYDRO_MUTATIONS", ""))
if _pending:
    sys.meta_path.insert(0, _Finder(_pending))
