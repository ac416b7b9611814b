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
