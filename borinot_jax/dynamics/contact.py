"""Rigid contacts: constrained forward dynamics, contact forces and the impact map.

A :class:`ContactModel` (static: part of the compiled program) declares the frames that may
touch something and how (:class:`ContactFrame`): a *point* contact holds the frame's origin
(3 rows: a foot, a gripper tip on a wall) and a *placement* contact holds the whole frame
(6 rows: a clamped end effector, a base on a rail). Which rows hold at a given node, and
where, is traced data (:class:`ContactState`), so a change of contact schedule never
recompiles: a released row is dropped from the constraint with a unit pivot (its force is
exactly 0 and the dynamics is the free one), so every problem keeps the shapes of its
declared contacts. A prismatic rail is a placement contact with the row along the rail
released (see :func:`rail_state`).

Conventions follow Pinocchio/Crocoddyl (``ContactModel3D/6D``, ``ImpulseModel3D/6D``):

- rows per contact, in the order declared: point ``(f_x, f_y, f_z)`` [N]; placement
  ``(f, n)`` (force [N], moment [N m]) — the wrench the environment applies to the robot at
  the frame, with the frame's axes (``axes="local"``, Pinocchio ``LOCAL``) or world-aligned
  axes at the frame's origin (``axes="world"``, ``LOCAL_WORLD_ALIGNED``);
- J (nc, nv): the rows' Jacobian, J v the frame's velocity in those axes; the constraint is
  J a + a0 = 0 with the drift a0 = J' v plus Baumgarte stabilisation
  ``a0 += Kp e + Kd (J v)`` (e: the frame's position error in its own axes for a point
  contact, log6(ref^-1 oMf) for a placement; Kp [1/s^2], Kd [1/s]); a point contact's
  drift is the classical acceleration of the frame's origin (Crocoddyl's 3D), a placement's
  the spatial one (Crocoddyl's 6D);
- forward dynamics (Pinocchio ``forwardDynamics``): M a = tau - b + J^T f, J a = -a0, with
  f = (J M^-1 J^T + damping I)^-1 (-a0 - J M^-1 (tau - b));
- impact (Pinocchio ``impulseDynamics``): M v+ = M v + J^T F, J v+ = -r J v, the impulse
  F [N s] and a restitution r in [0, 1]; the configuration does not move.

Derivatives, on the tangent space: :func:`contact_dynamics_jacobians` (a and f) by implicit
differentiation of the KKT conditions with the analytical RNEA derivatives (default;
``method="autodiff"``: forward mode through the whole solve, the reference, 2-3x slower),
:func:`contact_step_jacobians` (Euler/RK4 by the chain rule) and
:func:`impulse_step_jacobians` (the impact's KKT conditions likewise);
``tests/test_contact_dynamics.py`` checks values and derivatives against Crocoddyl's
``DifferentialActionModelContactFwdDynamics``, ``IntegratedActionModelEuler`` and
``ActionModelImpulseFwdDynamics``, against Pinocchio's
constrained dynamics for a rail, and against central differences.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from .. import linalg
from .._choices import ContactAxes, ContactType, Integrator, parse
from .._struct import struct
from . import spatial as sp
from .actuation import actuation_matrix
from .derivatives import JacobianMethod, euler_step_jacobians_of, rk4_step_jacobians_of
from .integrators import explicit_step
from .kinematics import frame_jacobian_from_placements, frame_placement
from .model import RobotModel
from .rigid_body import crba, forward_kinematics, joint_subspace, local_placements, nonlinear_effects
from .rnea_derivatives import inverse_dynamics, rnea_derivatives, world_kinematics
from .state import difference, integrate


def _mm(A, B):
    """A @ B (B a matrix or a vector) without a dot XLA:CPU would hand to Eigen: such a
    call inside the solver's per-node loop runs the loop op by op (linalg.small_matmul)."""
    if B.ndim == 1:
        return linalg.small_matmul(A, B[:, None])[:, 0]
    return linalg.small_matmul(A, B)


@dataclasses.dataclass(frozen=True)
class ContactFrame:
    """One declared contact: a label, the model's frame index, its type and axes."""

    name: str
    frame: int
    type: ContactType = ContactType.POINT
    axes: ContactAxes = ContactAxes.LOCAL

    def __post_init__(self):
        object.__setattr__(self, "type", parse(ContactType, self.type))
        object.__setattr__(self, "axes", parse(ContactAxes, self.axes))

    @property
    def dim(self) -> int:
        return 3 if self.type is ContactType.POINT else 6


@dataclasses.dataclass(frozen=True)
class ContactModel:
    """The contacts a problem may use (static, hashable).

    Attributes:
      contacts: the declared :class:`ContactFrame` s, in row order.
      damping: added to the diagonal of the Delassus matrix J M^-1 J^T (Pinocchio's
        ``JMinvJt_damping``); 0 needs linearly independent active rows.
    """

    contacts: tuple[ContactFrame, ...]
    damping: float = 0.0

    def __post_init__(self):
        names = [c.name for c in self.contacts]
        if len(set(names)) != len(names):
            raise ValueError(f"contact names must be unique, got {names}")
        if self.damping < 0:
            raise ValueError(f"the Delassus damping must be >= 0, got {self.damping}")

    @classmethod
    def of(cls, model: RobotModel, *specs, damping: float = 0.0) -> ContactModel:
        """From ``(frame_name, type[, axes])`` tuples; the label is the frame's name."""
        frames = []
        for spec in specs:
            name, *rest = spec
            frames.append(ContactFrame(name, model.frame_id(name), *rest))
        return cls(tuple(frames), damping)

    @property
    def nc(self) -> int:
        """Number of constraint rows."""
        return sum(c.dim for c in self.contacts)

    def rows(self, name: str) -> slice:
        """The rows (of J, a0, forces) of the contact called ``name``."""
        start = 0
        for c in self.contacts:
            if c.name == name:
                return slice(start, start + c.dim)
            start += c.dim
        raise KeyError(f"no contact {name!r}; declared: {[c.name for c in self.contacts]}")


@struct
class ContactState:
    """Traced per-node contact data of a :class:`ContactModel` with n contacts, nc rows.

    Attributes:
      active: (nc,) 1 where a row holds, 0 where it is released.
      position: (n, 3) reference position of each contact frame [m], world.
      rotation: (n, 3, 3) reference orientation (placement contacts), world.
      gains: (n, 2) Baumgarte gains (Kp [1/s^2], Kd [1/s]) of each contact.
    """

    active: jax.Array
    position: jax.Array
    rotation: jax.Array
    gains: jax.Array


@struct
class ContactMode:
    """Per-node data of a contact-dynamics step (``problem.ContactDynamics``).

    Attributes:
      state: the :class:`ContactState` held over the node's step.
      impact: (nc,) 1 on the rows an impact hits at the end of the step (touch-down), else 0.
      restitution: () the impact's restitution coefficient r in [0, 1].
    """

    state: ContactState
    impact: jax.Array
    restitution: jax.Array


def _per_row(contacts: ContactModel, per_contact):
    """(..., n) values per contact -> (..., nc) per constraint row."""
    return np.concatenate([np.repeat(per_contact[..., i : i + 1], c.dim, axis=-1)
                           for i, c in enumerate(contacts.contacts)], axis=-1)


def contact_modes(contacts: ContactModel, active, position=None, rotation=None, gains=(0.0, 0.0), impact=None,
                  restitution=0.0, dtype=jnp.float64) -> ContactMode:
    """N stacked :class:`ContactMode` s: ``active`` (N, nc) per row or (N, n) per contact;
    ``position`` (N, n, 3) or (n, 3), ``rotation`` (N, n, 3, 3) or (n, 3, 3) [world]; ``gains``
    (n, 2) or (2,); ``impact`` (N, nc) (default: the rows that become active at the next node,
    on every row active there — a touch-down stops all held rows)."""
    act = np.asarray(active, float)
    N = act.shape[0]
    n, nc = len(contacts.contacts), contacts.nc
    if act.ndim != 2 or act.shape[1] not in (n, nc):
        raise ValueError(f"active: expected (N, {n}) or (N, {nc}), got shape {act.shape}")
    if act.shape[1] != nc:
        act = _per_row(contacts, act)
    pos = np.zeros((n, 3)) if position is None else np.asarray(position, float)
    rot = np.tile(np.eye(3), (n, 1, 1)) if rotation is None else np.asarray(rotation, float)
    pos = np.broadcast_to(pos, (N, n, 3))
    rot = np.broadcast_to(rot, (N, n, 3, 3))
    g = np.broadcast_to(np.asarray(gains, float), (N, n, 2))
    if impact is None:
        nxt = np.concatenate([act[1:], act[-1:]], axis=0)
        touch = np.any((nxt > 0) & (act == 0), axis=1, keepdims=True)
        impact = np.where(touch, nxt, 0.0)
    imp = np.asarray(impact, float)
    if imp.shape != (N, nc):
        raise ValueError(f"impact: expected ({N}, {nc}), got shape {imp.shape}")
    cast = lambda a: jnp.asarray(a, dtype)  # noqa: E731
    return ContactMode(ContactState(cast(act), cast(pos), cast(rot), cast(g)), cast(imp),
                       cast(np.full(N, float(restitution))))


def contact_state(contacts: ContactModel, active=True, position=None, rotation=None, gains=(0.0, 0.0),
                  dtype=jnp.float64):
    """A :class:`ContactState`; ``active`` a bool / (n,) per contact / (nc,) per row."""
    n, nc = len(contacts.contacts), contacts.nc
    act = np.asarray(active, float)
    if act.ndim == 0:
        act = np.full(nc, float(act))
    elif act.shape == (n,) and n != nc:
        act = _per_row(contacts, act)
    if act.shape != (nc,):
        raise ValueError(f"active: expected a scalar, ({n},) or ({nc},), got shape {act.shape}")
    pos = np.zeros((n, 3)) if position is None else np.broadcast_to(np.asarray(position, float), (n, 3))
    rot = np.tile(np.eye(3), (n, 1, 1)) if rotation is None else np.broadcast_to(np.asarray(rotation, float), (n, 3, 3))
    g = np.broadcast_to(np.asarray(gains, float), (n, 2))
    return ContactState(*(jnp.asarray(a, dtype) for a in (act, pos, rot, g)))


def contact_state_at(model: RobotModel, contacts: ContactModel, q, active=True, gains=(0.0, 0.0)):
    """A :class:`ContactState` whose references are the contact frames' placements at q."""
    placements = [frame_placement(model, q, c.frame) for c in contacts.contacts]
    st = contact_state(contacts, active, gains=gains, dtype=q.dtype)
    return st.replace(position=jnp.stack([p for _, p in placements]), rotation=jnp.stack([R for R, _ in placements]))


def packed_state_size(contacts: ContactModel) -> int:
    """Length of :func:`pack_state`'s vector: nc + 14 n (active, positions, rotations, gains)."""
    return contacts.nc + 14 * len(contacts.contacts)


def pack_state(state: ContactState):
    """A :class:`ContactState` as one flat vector (a cost term's reference carries it, see
    :mod:`borinot_jax.costs.residuals.contact`); numpy or JAX arrays, leading axes kept."""
    xp = np if isinstance(state.active, np.ndarray) else jnp
    lead = state.active.shape[:-1]
    parts = (state.active, state.position, state.rotation, state.gains)
    return xp.concatenate([xp.reshape(a, lead + (-1,)) for a in parts], axis=-1)


def unpack_state(contacts: ContactModel, flat) -> ContactState:
    """The inverse of :func:`pack_state` for one state (flat: (packed_state_size,))."""
    n, nc = len(contacts.contacts), contacts.nc
    cuts = np.cumsum([nc, 3 * n, 9 * n])
    act, pos, rot, gains = jnp.split(flat, cuts)
    return ContactState(act, pos.reshape(n, 3), rot.reshape(n, 3, 3), gains.reshape(n, 2))


def released_state(contacts: ContactModel) -> ContactState:
    """Every row released, identity orientations (numpy): a harmless packed reference."""
    n = len(contacts.contacts)
    return ContactState(np.zeros(contacts.nc), np.zeros((n, 3)), np.tile(np.eye(3), (n, 1, 1)), np.zeros((n, 2)))


def rail_state(contacts: ContactModel, name: str, axis: int, state: ContactState) -> ContactState:
    """``state`` with the translation row ``axis`` (0, 1, 2) of placement contact ``name``
    released: a prismatic rail along that axis (world axis with ``axes="world"``)."""
    rows = contacts.rows(name)
    if rows.stop - rows.start != 6:
        raise ValueError(f"a rail needs a placement contact; {name!r} is a point contact")
    return state.replace(active=state.active.at[rows.start + axis].set(0.0))


# ---------------------------------------------------------------------------------------
# Kinematics of the constraint
# ---------------------------------------------------------------------------------------


def _bias_motion(model: RobotModel, q, v):
    """Per body b, from one forward pass: world placement (R, p), LOCAL twist (lin, ang) and
    LOCAL spatial acceleration at zero generalized acceleration, gravity left out (the
    drift J' v of the body's Jacobian; the forward pass of Pinocchio's RNEA at a = 0)."""
    local = local_placements(model, q)
    zero = jnp.zeros(3, q.dtype)
    world, vel, acc = [local[0]], [(v[:3], v[3:6])], [(zero, zero)]
    for b in range(1, model.nb):
        R, p = local[b]
        par = model.parents[b]
        world.append(sp.se3_compose(*world[par], R, p))
        vl, va = sp.motion_to_child(R, p, *vel[par])
        al, aa = sp.motion_to_child(R, p, *acc[par])
        S_l, S_a = joint_subspace(model, b)
        dq = v[5 + b]
        vl, va = vl + S_l * dq, va + S_a * dq
        cl, ca = sp.motion_cross_motion(vl, va, S_l * dq, S_a * dq)
        vel.append((vl, va))
        acc.append((al + cl, aa + ca))
    return world, vel, acc


def _frame_motion(model: RobotModel, motion, frame: int):
    """(R, p, J (6, nv) LOCAL, twist J v (6,), drift J' v (6,)) of a frame from _bias_motion."""
    world, vel, acc = motion
    b = model.frame_bodies[frame]
    Rf, pf = model.frame_rotation[frame], model.frame_translation[frame]
    R, p = sp.se3_compose(*world[b], Rf, pf)
    twist = jnp.concatenate(sp.motion_to_child(Rf, pf, *vel[b]))
    drift = jnp.concatenate(sp.motion_to_child(Rf, pf, *acc[b]))
    return R, p, frame_jacobian_from_placements(model, world, frame), twist, drift


def contact_jacobian(model: RobotModel, contacts: ContactModel, q):
    """J (nc, nv): the declared rows' Jacobian (see the module docstring for axes)."""
    world = forward_kinematics(model, q)
    rows = []
    for c in contacts.contacts:
        R, _ = sp.se3_compose(*world[model.frame_bodies[c.frame]], model.frame_rotation[c.frame],
                              model.frame_translation[c.frame])
        rows.append(_rotate_rows(c, R, frame_jacobian_from_placements(model, world, c.frame)))
    return jnp.concatenate(rows, axis=0)


def _rotate_rows(c: ContactFrame, R, rows_local):
    """Rows (dim, ...) of contact c from its LOCAL 6-row quantity (or its 3 linear rows)."""
    if c.type is ContactType.POINT:
        lin = rows_local[:3]
        return lin if c.axes is ContactAxes.LOCAL else _mm(R, lin)
    if c.axes is ContactAxes.LOCAL:
        return rows_local
    return jnp.concatenate([_mm(R, rows_local[:3]), _mm(R, rows_local[3:])], axis=0)


def contact_kinematics(model: RobotModel, contacts: ContactModel, state: ContactState, q, v):
    """(J (nc, nv), a0 (nc,)): the constraint J a + a0 = 0 of every declared row."""
    motion = _bias_motion(model, q, v)
    Js, a0s = [], []
    for i, c in enumerate(contacts.contacts):
        R, p, J, twist, drift = _frame_motion(model, motion, c.frame)
        kp, kd = state.gains[i, 0], state.gains[i, 1]
        if c.type is ContactType.POINT:
            a0 = drift[:3] + sp.cross(twist[3:], twist[:3])  # classical acceleration of the origin
            a0 = a0 + kp * sp.mtv(R, p - state.position[i]) + kd * twist[:3]
        else:
            Rr, pr = sp.se3_inv_compose(state.rotation[i], state.position[i], R, p)
            a0 = drift + kp * sp.log6(Rr, pr) + kd * twist
        Js.append(_rotate_rows(c, R, J))
        a0s.append(_rotate_rows(c, R, a0))
    return jnp.concatenate(Js, axis=0), jnp.concatenate(a0s)


# ---------------------------------------------------------------------------------------
# Dynamics
# ---------------------------------------------------------------------------------------


def _delassus_solve(contacts: ContactModel, state: ContactState, L, J, rhs):
    """(f, M^-1 J_m^T, L_D): f with D f = active * rhs, D = J_m M^-1 J_m^T + damping I +
    diag(1 - active), J_m = diag(active) J (released rows: f = 0); L: Cholesky factor of M,
    L_D: of D (the derivatives reuse both)."""
    act = state.active
    Jm = act[:, None] * J
    MinvJt = linalg.cho_solve(L, Jm.T)
    LD = linalg.cholesky(_mm(Jm, MinvJt) + jnp.diag(contacts.damping + (1.0 - act)))
    return linalg.cho_solve(LD, act * rhs), MinvJt, LD


def _kkt_solve(L, LD, Jm, MinvJt, R1, R2):
    """(X, Y) solving [[M, -J_m^T], [J_m, E]] (X, Y) = (R1, R2) with the factors L of M and
    L_D of the Delassus matrix D = J_m M^-1 J_m^T + E (from :func:`_delassus_solve`): the
    implicit derivatives of the contact dynamics and of the impact map."""
    MinvR1 = linalg.cho_solve(L, R1)
    Y = linalg.cho_solve(LD, R2 - _mm(Jm, MinvR1))
    return MinvR1 + _mm(MinvJt, Y), Y


def constrained_forward_dynamics(model: RobotModel, contacts: ContactModel, state: ContactState, q, v, tau):
    """(a (nv,), f (nc,)): the acceleration and contact forces under the active rows.

    tau: (nv,) generalized force (base wrench in the base frame, joint torques)."""
    M = crba(model, q)
    L = linalg.cholesky(M)
    J, a0 = contact_kinematics(model, contacts, state, q, v)
    a_free = linalg.cho_solve(L, tau - nonlinear_effects(model, q, v))
    f, MinvJt, _ = _delassus_solve(contacts, state, L, J, -a0 - _mm(J, a_free))
    return a_free + _mm(MinvJt, f), f


def contact_dynamics(model: RobotModel, contacts: ContactModel, state: ContactState, x, u):
    """(a (nv,), f (nc,)) at state x (nx,) under controls u (nu,) (rotor thrusts, torques)."""
    q, v = x[: model.nq], x[model.nq :]
    return constrained_forward_dynamics(model, contacts, state, q, v, _mm(actuation_matrix(model), u))


def contact_step(model: RobotModel, contacts: ContactModel, state: ContactState, x, u, dt,
                 integrator: Integrator = Integrator.EULER):
    """One discrete step of the constrained dynamics (the integrators of
    :mod:`~borinot_jax.dynamics.integrators`, the contact state held over the step)."""
    return explicit_step(lambda y: contact_dynamics(model, contacts, state, y, u)[0], x, dt, model.nq, integrator)


def contact_forces(model: RobotModel, contacts: ContactModel, state: ContactState, x, u):
    """f (nc,): the contact forces at (x, u) (the forces of an Euler step's node)."""
    return contact_dynamics(model, contacts, state, x, u)[1]


def impulse_dynamics(model: RobotModel, contacts: ContactModel, state: ContactState, q, v, restitution=0.0):
    """(v+ (nv,), F (nc,)): the velocity after an impact on the active rows and the impulse
    [N s] (the contact state's references and gains are not used)."""
    M = crba(model, q)
    L = linalg.cholesky(M)
    J = contact_jacobian(model, contacts, q)
    F, MinvJt, _ = _delassus_solve(contacts, state, L, J, -(1.0 + restitution) * _mm(J, v))
    return v + _mm(MinvJt, F), F


def impulse_step(model: RobotModel, contacts: ContactModel, state: ContactState, x, restitution=0.0):
    """x+ = (q, v+): the impact map of a touch-down (Crocoddyl's impulse node)."""
    q, v = x[: model.nq], x[model.nq :]
    v_plus, _ = impulse_dynamics(model, contacts, state, q, v, restitution)
    return jnp.concatenate([q, v_plus])


# ---------------------------------------------------------------------------------------
# Derivatives (forward-mode, on the tangent space)
# ---------------------------------------------------------------------------------------


def contact_step_jacobians(model: RobotModel, contacts: ContactModel, state: ContactState, x, u, dt,
                           integrator: Integrator = Integrator.EULER,
                           method: JacobianMethod = JacobianMethod.STRUCTURED):
    """(x' (nx,), Fx (ndx, ndx), Fu (ndx, nu)) of :func:`contact_step`; ``method``
    ``structured`` (the chain rule of the step through :func:`contact_dynamics_jacobians`'s
    implicit derivatives) or ``autodiff`` (forward mode through everything, the reference)."""
    if parse(JacobianMethod, method) is JacobianMethod.STRUCTURED:
        def derivs(y):
            a, _, a_x, a_u, _, _ = contact_dynamics_jacobians(model, contacts, state, y, u)
            return a, a_x, a_u
        if parse(Integrator, integrator) is Integrator.EULER:
            return euler_step_jacobians_of(derivs, x, dt, model.nq)
        return rk4_step_jacobians_of(derivs, x, dt, model.nq)
    x_next = contact_step(model, contacts, state, x, u, dt, integrator)

    def perturbed(dx, du):
        return difference(x_next, contact_step(model, contacts, state, integrate(x, dx), u + du, dt, integrator))

    Fx, Fu = jax.jacfwd(perturbed, argnums=(0, 1))(jnp.zeros(model.ndx, x.dtype), jnp.zeros(model.nu, x.dtype))
    return x_next, Fx, Fu


def contact_dynamics_jacobians(model: RobotModel, contacts: ContactModel, state: ContactState, x, u,
                               method: JacobianMethod = JacobianMethod.STRUCTURED):
    """(a, f, da/dx (nv, ndx), da/du (nv, nu), df/dx (nc, ndx), df/du (nc, nu)) at (x, u):
    Crocoddyl's differential model's ``xout``, ``Fx``, ``Fu``, ``df_dx``, ``df_du``.

    ``structured``: implicit differentiation of the KKT conditions at the solution (a, f),
    with J_m = diag(active) J and E = diag(damping + 1 - active)::

        r1 = ID(q, v, a) - B u - J_m(q)^T f = 0,   r2 = J_m(q) a + a0_m(q, v) + E f = 0,
        [[M, -J_m^T], [J_m, E]] d(a, f) = -(dr1, dr2)

    with the analytical RNEA derivatives for dID (:mod:`.rnea_derivatives`), forward mode for
    the constraint's own terms (d(J^T f)/dq, d(J a + a0)/dx at fixed a and f: kinematics only)
    and the system solved by the Cholesky factors of M and of the Delassus matrix.
    ``autodiff``: forward mode through the whole solve (the reference).
    """
    if parse(JacobianMethod, method) is JacobianMethod.STRUCTURED:
        return _contact_dynamics_jacobians_structured(model, contacts, state, x, u)

    def both(dx, du):
        return contact_dynamics(model, contacts, state, integrate(x, dx), u + du)

    zx, zu = jnp.zeros(model.ndx, x.dtype), jnp.zeros(model.nu, x.dtype)
    (da_dx, da_du), (df_dx, df_du) = jax.jacfwd(both, argnums=(0, 1))(zx, zu)
    a, f = both(zx, zu)
    return a, f, da_dx, da_du, df_dx, df_du


def _contact_dynamics_jacobians_structured(model, contacts, state, x, u):
    nq, nv = model.nq, model.nv
    q, v = x[:nq], x[nq:]
    B = actuation_matrix(model)
    wk = world_kinematics(model, q, v)
    L = linalg.cholesky(wk.M)
    act = state.active
    J, a0 = contact_kinematics(model, contacts, state, q, v)
    Jm = act[:, None] * J
    a_free = linalg.cho_solve(L, _mm(B, u) - inverse_dynamics(model, wk, v, jnp.zeros_like(v)))
    f, MinvJt, LD = _delassus_solve(contacts, state, L, J, -a0 - _mm(J, a_free))
    a = a_free + _mm(MinvJt, f)
    _, dID_dq, dID_dv = rnea_derivatives(model, wk, v, a)

    def constraint_terms(dq, dv):  # at fixed (a, f), on the tangent at x
        y = integrate(x, jnp.concatenate([dq, dv]))
        Jy, a0y = contact_kinematics(model, contacts, state, y[:nq], y[nq:])
        return _mm(Jy.T, act * f), act * (_mm(Jy, a) + a0y)

    zeros = jnp.zeros(nv, x.dtype)
    (JTf_q, _), (c_q, c_v) = jax.jacfwd(constraint_terms, argnums=(0, 1))(zeros, zeros)
    nc = J.shape[0]
    R1 = jnp.concatenate([JTf_q - dID_dq, -dID_dv, B], axis=1)  # -(dr1/dx, dr1/du)
    R2 = -jnp.concatenate([c_q, c_v, jnp.zeros((nc, model.nu), x.dtype)], axis=1)  # -(dr2/...)
    da, df = _kkt_solve(L, LD, Jm, MinvJt, R1, R2)
    ndx = 2 * nv
    return a, f, da[:, :ndx], da[:, ndx:], df[:, :ndx], df[:, ndx:]


def contact_force_jacobians(model: RobotModel, contacts: ContactModel, state: ContactState, x, u):
    """(f (nc,), df/dx (nc, ndx), df/du (nc, nu)) (Crocoddyl's ``df_dx``, ``df_du``)."""
    _, f, _, _, df_dx, df_du = contact_dynamics_jacobians(model, contacts, state, x, u)
    return f, df_dx, df_du


def impulse_step_jacobians(model: RobotModel, contacts: ContactModel, state: ContactState, x, restitution=0.0,
                           method: JacobianMethod = JacobianMethod.STRUCTURED):
    """(x+ (nx,), Fx (ndx, ndx), F (nc,), dF/dx (nc, ndx)) of the impact map.

    ``structured``: implicit differentiation of the impact's KKT conditions (J_m, E as in
    :func:`contact_dynamics_jacobians`, w = v+ - v)::

        r1 = M(q) w - J_m(q)^T F = 0,   r2 = J_m(q) (v+ + r v) + E F = 0

    with d(M w)/dq = dID/dq(q, 0, w) - dID/dq(q, 0, 0) (the analytical RNEA derivatives),
    forward mode for the constraint's d(J_m^T F)/dq, d(J_m (v+ + r v))/dq, and the factors of
    M and of the Delassus matrix; the configuration does not move (dq+ = dq).
    ``autodiff``: forward mode through the whole map (the reference).
    """
    nq, nv = model.nq, model.nv
    if parse(JacobianMethod, method) is JacobianMethod.STRUCTURED:
        q, v = x[:nq], x[nq:]
        zeros = jnp.zeros(nv, x.dtype)
        wk = world_kinematics(model, q, zeros)
        L = linalg.cholesky(wk.M)
        act = state.active
        J = contact_jacobian(model, contacts, q)
        Jm = act[:, None] * J
        F, MinvJt, LD = _delassus_solve(contacts, state, L, J, -(1.0 + restitution) * _mm(J, v))
        w = _mm(MinvJt, F)
        v_plus = v + w
        dMw_dq = rnea_derivatives(model, wk, zeros, w)[1] - rnea_derivatives(model, wk, zeros, zeros)[1]

        def constraint_terms(dq):  # at fixed (v+, v, F), along the configuration tangent
            Jy = contact_jacobian(model, contacts, integrate(x, jnp.concatenate([dq, zeros]))[:nq])
            return _mm(Jy.T, act * F), act * _mm(Jy, v_plus + restitution * v)

        JTF_q, c_q = jax.jacfwd(constraint_terms)(zeros)
        R1 = jnp.concatenate([JTF_q - dMw_dq, wk.M], axis=1)  # -(dr1/dq, dr1/dv)
        R2 = -jnp.concatenate([c_q, restitution * Jm], axis=1)  # -(dr2/dq, dr2/dv)
        dv_plus, dF = _kkt_solve(L, LD, Jm, MinvJt, R1, R2)
        eye = jnp.eye(nv, dtype=x.dtype)
        Fx = jnp.concatenate([jnp.concatenate([eye, jnp.zeros((nv, nv), x.dtype)], axis=1), dv_plus], axis=0)
        return jnp.concatenate([q, v_plus]), Fx, F, dF

    def both(dx):
        y = integrate(x, dx)
        v_plus, F = impulse_dynamics(model, contacts, state, y[:nq], y[nq:], restitution)
        return jnp.concatenate([y[:nq], v_plus]), F

    x_plus, F = both(jnp.zeros(model.ndx, x.dtype))

    def tangent(dx):
        y, F = both(dx)
        return difference(x_plus, y), F

    Fx, dF = jax.jacfwd(tangent)(jnp.zeros(model.ndx, x.dtype))
    return x_plus, Fx, F, dF
