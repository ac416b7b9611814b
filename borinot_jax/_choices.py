"""Static choices as string enums, and the choices that mission files spell.

A choice is an :class:`enum.StrEnum`: it compares and hashes as its string, so files and
callers may spell it as a string, while code branches on members. :func:`parse` turns a
string into a member with a message that lists the valid spellings (files use
``Node.choice``, which adds the file and key path).

The enums defined here are the ones mission files name, kept free of JAX so that reading a
file needs none; solver-internal choices (``costs.Hessian``, ``solvers.LineSearch``,
``dynamics.JacobianMethod``) live with their owners.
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


class Integrator(enum.StrEnum):
    """Discretisation of the dynamics: ``euler`` (semi-implicit, Crocoddyl's) or ``rk4``."""

    EULER = "euler"
    RK4 = "rk4"


class BoundFeedback(enum.StrEnum):
    """Feedback of the free controls that sit on their bound (``solvers.FDDP.bound_feedback``).

    ``keep``: Crocoddyl's gains (the feedback row stays, so ``K dx`` may push the control
    outward, into a clamp the model does not see). ``drop`` (the solver's default): no feedback
    on them (the model then matches the clamped rollout to first order). ``on_stall``: Crocoddyl's gains until a
    damped stop the re-check cannot improve, then ``drop`` for the rest of the solve.
    """

    KEEP = "keep"
    DROP = "drop"
    ON_STALL = "on_stall"

    @classmethod
    def of(cls, value) -> BoundFeedback:
        """A member from its spelling, or from a bool (True: keep, False: drop)."""
        if isinstance(value, bool):
            return cls.KEEP if value else cls.DROP
        return parse(cls, value)


class ValueHessian(enum.StrEnum):
    """How the backward pass forms the value function's Hessian from a node's gains
    (``solvers.FDDP.value_hessian``).

    ``shortcut``: Crocoddyl's ``Vxx = Qxx + Qxu K``, exact for the optimal K of the free set.
    ``closed_loop``: ``Vxx = Qxx + K'Quu K + K'Qxu' + Qxu K``, the Hessian of the closed loop of
    any K (Tassa et al.'s box-DDP form; equal in exact arithmetic, rounded differently). A
    ``bound_feedback`` of ``drop`` always uses the closed-loop form where it drops a row.
    """

    SHORTCUT = "shortcut"
    CLOSED_LOOP = "closed_loop"


class ContactType(enum.StrEnum):
    """A rigid contact: ``point`` (the frame's origin is held, 3 rows) or ``placement`` (the
    frame, 6 rows)."""

    POINT = "point"
    PLACEMENT = "placement"


class ContactAxes(enum.StrEnum):
    """Axes of a contact's rows and forces: ``local`` (the frame's) or ``world`` (world-aligned
    axes at the frame's origin; Pinocchio ``LOCAL_WORLD_ALIGNED``)."""

    LOCAL = "local"
    WORLD = "world"


class StageKind(enum.StrEnum):
    """A mission stage: ``navigation`` (getting somewhere) or ``task`` (doing something there)."""

    NAVIGATION = "navigation"
    TASK = "task"


class Activation(enum.StrEnum):
    """A cost term's activation: ``quadratic`` or ``barrier`` (zero inside bounds)."""

    QUADRATIC = "quadratic"
    BARRIER = "barrier"


class SolverKind(enum.StrEnum):
    """A mission's solver (``solver.kind``): ``box_fddp`` (default), ``box_ddp``, ``fddp``,
    ``ddp``. The last two ignore the control bounds."""

    BOX_FDDP = "box_fddp"
    BOX_DDP = "box_ddp"
    FDDP = "fddp"
    DDP = "ddp"

    @property
    def box(self) -> bool:
        """Whether the solver enforces the control bounds."""
        return self in (SolverKind.BOX_FDDP, SolverKind.BOX_DDP)


def _label(kind: type) -> str:
    """'JacobianMethod' -> 'jacobian method'."""
    name = kind.__name__
    return "".join(" " + c.lower() if c.isupper() and i else c.lower() for i, c in enumerate(name))
