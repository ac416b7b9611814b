"""Deferred imports, so that modules which only *describe* things stay free of JAX.

``jnp = lazy("jax.numpy")`` binds a stand-in whose first attribute access imports the module.
The residual kinds use it: their YAML readers run during validation (no JAX wanted there),
their values and Jacobians run while tracing (JAX is imported by then anyway).
"""

from __future__ import annotations

import importlib
from types import ModuleType


class _LazyModule:
    __slots__ = ("_name",)

    def __init__(self, name: str):
        object.__setattr__(self, "_name", name)

    def _module(self) -> ModuleType:
        return importlib.import_module(self._name)

    def __getattr__(self, attr: str):
        return getattr(self._module(), attr)

    def __repr__(self) -> str:
        return f"<lazy module {self._name!r}>"


def lazy(name: str):
    """A stand-in for module ``name`` that imports it on first attribute access."""
    return _LazyModule(name)


def lazy_exports(package: str, exports: dict[str, str]):
    """``(__getattr__, __dir__)`` for a package whose public names live in its submodules.

    ``exports`` maps a public name to ``"submodule"`` (same name there) or
    ``"submodule:attribute"``. A name is imported from its submodule on first access and
    cached in the package; a submodule is reachable as an attribute too. So
    ``from borinot_jax.dynamics import load_description`` imports the description module
    alone (no JAX), and ``bd.step`` pulls JAX in only when used.
    """
    import sys

    def __getattr__(name: str):
        target = exports.get(name)
        if target is None:
            try:
                return importlib.import_module(f"{package}.{name}")
            except ModuleNotFoundError as err:
                if err.name != f"{package}.{name}":
                    raise
                raise AttributeError(f"module {package!r} has no attribute {name!r}") from None
        sub, _, attr = target.partition(":")
        value = getattr(importlib.import_module(f"{package}.{sub}"), attr or name)
        setattr(sys.modules[package], name, value)
        return value

    def __dir__():
        return sorted(set(exports) | set(vars(sys.modules[package])))

    return __getattr__, __dir__
