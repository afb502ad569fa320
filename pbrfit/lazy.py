"""Public names of a package loaded on first use, so that importing the package (and
``pbrfit --help``) does not import what they need (JAX above all)."""

from __future__ import annotations

import importlib
import sys

__all__ = ["lazy_exports"]


def lazy_exports(package: str, exports: dict[str, str]):
    """``(__getattr__, __dir__)`` for ``package``: each name of ``exports`` (name -> the
    submodule that defines it) is imported when first asked for, then kept; so is a public
    submodule asked for by name (``pbrfit.aot.enable_caches()`` after a bare ``import pbrfit``,
    as the README writes it)."""

    def __getattr__(name):
        if name in exports:
            value = getattr(importlib.import_module(f".{exports[name]}", package), name)
            setattr(sys.modules[package], name, value)
            return value
        if not name.startswith("_"):
            try:
                return importlib.import_module(f".{name}", package)
            except ModuleNotFoundError as e:
                if e.name != f"{package}.{name}":       # the submodule exists; something it imports does not
                    raise
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    def __dir__():
        return sorted(set(vars(sys.modules[package])) | set(exports))

    return __getattr__, __dir__
