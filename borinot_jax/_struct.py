"""Frozen dataclasses that are JAX pytrees.

The rule (MuJoCo MJX's, made explicit): a field declared with :func:`static_field` is
static metadata (part of the compiled program: sizes, topology, names, callables); every
other field is a pytree child (traced: it can change without recompiling, be vmapped and
be differentiated). Static fields must be hashable (ints, strings, tuples, callables).
"""

from __future__ import annotations

import dataclasses
from typing import Any, TypeVar

import jax

T = TypeVar("T")


def static_field(**kwargs: Any) -> Any:
    """A dataclass field that is static (compile-time) metadata, not a traced leaf."""
    return dataclasses.field(metadata={"static": True}, **kwargs)


def struct(cls: type[T]) -> type[T]:
    """Decorate ``cls`` as a frozen dataclass registered as a JAX pytree.

    Adds ``replace(**changes)`` returning a modified copy.
    """
    cls = dataclasses.dataclass(frozen=True)(cls)
    fields = dataclasses.fields(cls)
    data = [f.name for f in fields if not f.metadata.get("static", False)]
    meta = [f.name for f in fields if f.metadata.get("static", False)]
    jax.tree_util.register_dataclass(cls, data_fields=data, meta_fields=meta)

    def replace(self, **changes):
        return dataclasses.replace(self, **changes)

    cls.replace = replace  # type: ignore[attr-defined]
    return cls
