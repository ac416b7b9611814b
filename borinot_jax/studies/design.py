"""Design parameters: named physical quantities of the robot mapped onto ``RobotModel`` leaves.

A design is a vector θ of parameter values (SI units). :func:`apply_design` returns the
problem with its robot model (``problem.params``) and control bounds changed accordingly; it
is a pure JAX function of θ, so ``jax.grad`` of any function of the solver's optimum reaches θ
through the implicit adjoint (``solvers.solve``).

Kinds (``ParameterSpec.kind``) and what each one changes:

- ``link_mass`` [kg] (``joint``): the mass of the link moved by that joint; its centre of mass
  stays, its inertia scales with the mass (same shape, denser material).
- ``end_mass`` [kg] (``frame``): a point mass added at a frame's origin (e.g. a tip mass at the
  tail's end): the body's mass, centre of mass and inertia (parallel-axis theorem) change.
  Nominal 0.
- ``link_length`` [m] (``joint``, optional ``to``): the distance from that joint to the next
  joint of its link (or to the frame ``to``). The link's mass distribution is stretched along
  that direction by s = L / L0: child joint, frames, centre of mass move as p + (s - 1)(p.e)e,
  and the inertia is that of the stretched distribution (second moment P S P^T with
  P = I + (s - 1) e e^T).
- ``rotor_arm`` [m]: the horizontal distance of every rotor from the base's z axis (all rotors
  moved radially, heights kept).
- ``moment_ratio`` [m]: every rotor's drag-moment / thrust ratio c.
- ``thrust_limit`` [N]: every rotor's maximum thrust (model and the problem's control bounds).
- ``torque_limit`` [N m] (``joint``): the joint's symmetric torque bound (model and problem).

The two limits are for sweeps: the implicit adjoint holds the controls on an active bound
fixed and does not carry a bound's own motion, so their metric gradients are not computed
(reported as NaN) and an ``optimise`` block refuses them (:data:`DIFFERENTIABLE`).

The control regularisation references of a compiled mission stay the nominal robot's hover
controls: a design that needs more thrust to hover pays for it in the cost.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .._lazy import lazy

jnp = lazy("jax.numpy")  # validation (schema.py) reads KINDS without importing JAX

KINDS = {
    "link_mass": ("kg", ("joint",), ()),
    "end_mass": ("kg", ("frame",), ()),
    "link_length": ("m", ("joint",), ("to",)),
    "rotor_arm": ("m", (), ()),
    "moment_ratio": ("m", (), ()),
    "thrust_limit": ("N", (), ()),
    "torque_limit": ("N m", ("joint",), ()),
}

#: Kinds whose metric gradients the implicit adjoint gives (see the module docstring).
DIFFERENTIABLE = frozenset(KINDS) - {"thrust_limit", "torque_limit"}


@dataclasses.dataclass(frozen=True)
class ParameterSpec:
    """One design parameter: its name, kind (see the module docstring), the robot element it
    acts on (``joint`` / ``frame`` / ``to``), bounds [lo, hi] in SI units, and its nominal value
    (the robot's own; filled by :func:`nominal_values`)."""

    name: str
    kind: str
    lower: float
    upper: float
    joint: str | None = None
    frame: str | None = None
    to: str | None = None

    @property
    def unit(self) -> str:
        return KINDS[self.kind][0]


def _link_body(model, joint: str) -> int:
    return model.joint_id(joint) + 1


def _link_vector(model, p: ParameterSpec):
    """(body, vector from the joint to the link's far end, in the body frame) of a link_length."""
    b = _link_body(model, p.joint)
    if p.to is not None:
        return b, model.frame_translation[model.frame_id(p.to)]
    children = model.children(b)
    if not children:
        raise KeyError(f"{p.name}: the link of joint {p.joint!r} has no child joint; name its far end with 'to: <frame>'")
    return b, model.joint_translation[children[0]]


def nominal_values(model, params: tuple[ParameterSpec, ...]) -> np.ndarray:
    """(P,) the robot's own value of each parameter."""
    out = []
    for p in params:
        if p.kind == "link_mass":
            v = model.body_mass[_link_body(model, p.joint)]
        elif p.kind == "end_mass":
            v = 0.0
        elif p.kind == "link_length":
            v = jnp.linalg.norm(_link_vector(model, p)[1])
        elif p.kind == "rotor_arm":
            v = jnp.mean(jnp.linalg.norm(model.rotor_position[:, :2], axis=1))
        elif p.kind == "moment_ratio":
            v = jnp.mean(model.rotor_moment_ratio)
        elif p.kind == "thrust_limit":
            v = jnp.max(model.thrust_bounds[:, 1])
        else:
            v = model.torque_bounds[model.joint_id(p.joint), 1]
        out.append(float(v))
    return np.asarray(out)


def _second_moment(inertia):
    """Second moment S = sum m r r^T of a mass distribution from its inertia I = tr(S) 1 - S."""
    return 0.5 * jnp.trace(inertia) * jnp.eye(3, dtype=inertia.dtype) - inertia


def _inertia(second_moment):
    return jnp.trace(second_moment) * jnp.eye(3, dtype=second_moment.dtype) - second_moment


def apply_parameter(model, p: ParameterSpec, value):
    """The model with one parameter set to ``value`` (a traced scalar)."""
    if p.kind == "link_mass":
        b = _link_body(model, p.joint)
        scale = value / model.body_mass[b]
        return model.replace(body_mass=model.body_mass.at[b].set(value),
                             body_inertia=model.body_inertia.at[b].multiply(scale))
    if p.kind == "end_mass":
        f = model.frame_id(p.frame)
        b = model.frame_bodies[f]
        m0, c0, r = model.body_mass[b], model.body_com[b], model.frame_translation[f]
        m = m0 + value
        c = (m0 * c0 + value * r) / m
        eye = jnp.eye(3, dtype=model.dtype)

        def shift(mass, d):  # parallel axis: inertia of a point mass at offset d
            return mass * (jnp.dot(d, d) * eye - jnp.outer(d, d))

        inertia = model.body_inertia[b] + shift(m0, c0 - c) + shift(value, r - c)
        return model.replace(body_mass=model.body_mass.at[b].set(m), body_com=model.body_com.at[b].set(c),
                             body_inertia=model.body_inertia.at[b].set(inertia))
    if p.kind == "link_length":
        b, vec = _link_vector(model, p)
        length0 = jnp.linalg.norm(vec)
        e = vec / length0
        s = value / length0
        P = jnp.eye(3, dtype=model.dtype) + (s - 1.0) * jnp.outer(e, e)
        stretch = lambda pts: pts + (s - 1.0) * (pts @ e)[..., None] * e  # noqa: E731
        children = list(model.children(b))
        frames = [i for i, fb in enumerate(model.frame_bodies) if fb == b]
        jt = model.joint_translation.at[jnp.asarray(children, int)].set(stretch(model.joint_translation[jnp.asarray(children, int)])) \
            if children else model.joint_translation
        ft = model.frame_translation.at[jnp.asarray(frames, int)].set(stretch(model.frame_translation[jnp.asarray(frames, int)]))
        # the distribution about its (moved) COM stretches by P: S' = P S P^T
        S = _second_moment(model.body_inertia[b])
        inertia = _inertia(P @ S @ P.T)
        return model.replace(joint_translation=jt, frame_translation=ft,
                             body_com=model.body_com.at[b].set(stretch(model.body_com[b])),
                             body_inertia=model.body_inertia.at[b].set(inertia))
    if p.kind == "rotor_arm":
        xy = model.rotor_position[:, :2]
        radius = jnp.linalg.norm(xy, axis=1, keepdims=True)
        return model.replace(rotor_position=model.rotor_position.at[:, :2].set(xy / radius * value))
    if p.kind == "moment_ratio":
        return model.replace(rotor_moment_ratio=jnp.full_like(model.rotor_moment_ratio, value))
    if p.kind == "thrust_limit":
        return model.replace(thrust_bounds=model.thrust_bounds.at[:, 1].set(value))
    j = model.joint_id(p.joint)
    return model.replace(torque_bounds=model.torque_bounds.at[j].set(jnp.stack([-value, value])))


def apply_design(problem, params: tuple[ParameterSpec, ...], theta):
    """The problem for design ``theta`` (P,): its robot model and, for the limits, its control
    bounds (every node). Pure JAX: differentiable in ``theta``."""
    model = problem.params
    for i, p in enumerate(params):
        model = apply_parameter(model, p, theta[i])
    if not any(p.kind in ("thrust_limit", "torque_limit") for p in params):
        return problem.replace(params=model)
    u_lb = jnp.broadcast_to(model.u_lb, problem.u_lb.shape)
    u_ub = jnp.broadcast_to(model.u_ub, problem.u_ub.shape)
    return problem.replace(params=model, u_lb=u_lb, u_ub=u_ub)
