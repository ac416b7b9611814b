"""Static choices (integrator, Hessian, MPC kind, ...) as string enums.

A choice is an :class:`enum.StrEnum`: it compares and hashes as its string, so files and
callers may spell it as a string, while code branches on members. :func:`parse` turns a
string into a member with a message that lists the valid spellings.
"""

from __future__ import annotations

import enum
from typing import TypeVar

E = TypeVar("E", bound=enum.StrEnum)


def parse(kind: type[E], value) -> E:
    """``kind(value)``, or a ValueError naming the choice and its valid values."""
    try:
        return kind(value)
    except ValueError:
        valid = ", ".join(repr(k.value) for k in kind)
        raise ValueError(f"unknown {_label(kind)} {value!r}; expected one of {valid}") from None


def _label(kind: type) -> str:
    """'JacobianMethod' -> 'jacobian method'."""
    name = kind.__name__
    return "".join(" " + c.lower() if c.isupper() and i else c.lower() for i, c in enumerate(name))
