"""How far a solved mission's task stages are from their frame targets (issue 19 item 2).

A waypoint the robot cannot reach (too far for the thrust limit in the time given, a target
inside the robot or out of an arm's reach) is not an error of the solver: box-FDDP converges
to the best compromise the weights allow, and says ``converged``. The command line must not
let that pass as a success. :func:`task_misses` measures, on the solution, the distance of
every frame-position target of the mission (``frame_translation`` and ``frame_placement``
terms of task stages and of the terminal node) from where the frame actually is, at every
node the term applies, and reports those beyond a tolerance.

Pinocchio forward kinematics on the description (no JAX: microseconds, nothing to compile).
Components whose activation weight is 0 are not targets (``foot_on_ground``'s z-only
translation); a placement counts its position only when all three of its translation weights
are positive (its residual's translation is in the frame's axes, not the world's).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .._choices import StageKind

#: Distance [m] beyond which a frame target counts as missed by the command line.
DEFAULT_MISS_TOLERANCE_M = 0.10


@dataclasses.dataclass(frozen=True)
class TaskMiss:
    """A frame target the solution misses: the worst node of one term."""

    stage: str
    term: str
    frame: str
    node: int
    time_s: float
    target_m: tuple[float | None, float | None, float | None]  # None: not a target component
    reached_m: tuple[float, float, float]
    distance_m: float

    def line(self) -> str:
        t = ", ".join("any" if v is None else f"{v:.3g}" for v in self.target_m)
        r = ", ".join(f"{v:.3g}" for v in self.reached_m)
        return (f"stage {self.stage!r}, term {self.term!r}: frame {self.frame} is {self.distance_m:.3g} m from its "
                f"target ({t}) at t = {self.time_s:.3g} s (reached {r})")


def _position_mask(term) -> np.ndarray | None:
    """(3,) bool world components that are targets, or None (no position target)."""
    w = None if term.act_weights is None else np.asarray(term.act_weights, float)
    if term.kind == "frame_translation":
        return np.ones(3, bool) if w is None else w[:3] > 0
    if term.kind == "frame_placement":
        return np.ones(3, bool) if w is None or np.all(w[:3] > 0) else None
    return None


@dataclasses.dataclass(frozen=True)
class FrameTarget:
    """A frame-position target of a mission: ``term`` of ``stage`` wants ``frame`` at
    ``target`` (world [m]; the components where ``mask`` is False are not targets) on
    ``nodes``."""

    stage: str
    term: str
    frame: str
    target: np.ndarray
    mask: np.ndarray
    nodes: range


def frame_targets(spec, n_states: int | None = None) -> list[FrameTarget]:
    """Every frame-position target of ``spec``'s task stages and terminal node (the terminal
    node is ``n_states - 1``, default ``spec.n_nodes``)."""
    last = spec.n_nodes if n_states is None else n_states - 1
    first = np.cumsum([0] + [st.nodes for st in spec.stages])
    groups = [(st.name, st.terms, range(first[i], first[i] + max(st.nodes, 1)))
              for i, st in enumerate(spec.stages) if st.kind is StageKind.TASK]
    groups.append(("terminal", spec.terminal, range(last, last + 1)))
    out = []
    for stage, terms, nodes in groups:
        for term in terms:
            mask = _position_mask(term)
            if mask is None or not mask.any() or term.frame is None or term.ref is None or term.weight <= 0:
                continue
            out.append(FrameTarget(stage, term.name, term.frame, np.asarray(term.ref, float)[:3], mask, nodes))
    return out


def task_distances(spec, xs) -> list[TaskMiss]:
    """Every frame-position target of ``spec``'s task stages and terminal node, with the
    solution's worst distance from it (xs: (n_nodes + 1, nx), the unpadded states)."""
    import pinocchio as pin

    xs = np.asarray(xs, float)
    pm = spec.robot.description.pin_model
    pd = pm.createData()
    cache: dict[int, object] = {}

    def placement(k: int, frame: str):
        if k not in cache:
            pin.framesForwardKinematics(pm, pd, xs[k, : pm.nq])
            cache[k] = [pd.oMf[i].translation.copy() for i in range(len(pm.frames))]
        return cache[k][pm.getFrameId(frame)]

    out = []
    for ft in frame_targets(spec, len(xs)):
        best = None
        for k in ft.nodes:
            k = min(k, len(xs) - 1)
            p = placement(k, ft.frame)
            d = float(np.linalg.norm((p - ft.target)[ft.mask]))
            if best is None or d > best[0]:
                best = (d, k, p)
        d, k, p = best
        wanted = tuple(float(v) if m else None for v, m in zip(ft.target, ft.mask, strict=True))
        out.append(TaskMiss(ft.stage, ft.term, ft.frame, int(k), float(k * spec.dt), wanted,
                            tuple(float(v) for v in p), d))
    return out


def task_misses(spec, xs, tolerance_m: float = DEFAULT_MISS_TOLERANCE_M) -> list[TaskMiss]:
    """The targets of :func:`task_distances` missed by more than ``tolerance_m`` [m]."""
    return [m for m in task_distances(spec, xs) if m.distance_m > tolerance_m]
