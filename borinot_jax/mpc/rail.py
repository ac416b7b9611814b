"""Rail-MPC (the paper's): track an offline trajectory with a weighted state cost.

Per running node k at time t_k = t + k dt [s] (N nodes, then a terminal node)::

    1/2 |x_k (-) x_ref(t_k)|^2_Wx + 1/2 |u_k - u_ref|^2_Wu        terminal: factor * 1/2 |x_N (-) x_ref(t_N)|^2_Wx

Through contact phases (``contact_plan``) the problem has the plan's contacts, each step the
plan's contact mode at its start (:func:`~borinot_jax.mpc.reference.modes_at`), and a
running term per contact ``1/2 |f_c,k - f_c,plan(t_k)|^2_Wf`` that keeps the predicted
contact forces at the plan's: without it the model's rigid, bilateral contact lets the plan
lean on forces a real wall cannot give (pulls, or a vertical load it cannot hold by friction).

x_ref is the offline solution interpolated on the manifold, a hover hold after its end
(:func:`~borinot_jax.mpc.reference.state_at`). u_ref is the hover controls (``control_ref=
"hover"``) or zero (``"zero"``); either way the fallback control of a failed first tick is
the hover controls (the reference's ``u_hover``), never u_ref.

Default weights are per tangent group (:data:`RAIL_STATE_GROUP_WEIGHTS`, expanded for any
number of joints by :func:`rail_state_weights`), after eagle-mpc's
hexacopter370_flying_arm_3 rail weights (80/1 split between position-like and rate terms)
scaled for Borinot.
"""

from __future__ import annotations

from typing import Any, ClassVar

import jax
import jax.numpy as jnp
import numpy as np

from .._struct import static_field, struct
from ..costs import CostData, CostStack, make_residual
from ..dynamics import state as st
from ..dynamics.contact import pack_state
from .reference import forces_at, modes_at
from .tick import MPC, ControllerKind, MPCConfig, MPCParams, actuator_bounds, make_reference, template_problem

# Tangent-group weights of the state tracking cost (see dynamics.state.tangent_groups).
RAIL_STATE_GROUP_WEIGHTS = {
    "base_position": 1000.0, "base_orientation": 500.0, "joints": 50.0,
    "base_linear_velocity": 50.0, "base_angular_velocity": 20.0, "joint_velocities": 2.0,
}
RAIL_CONTROL_WEIGHT = 0.1
RAIL_FORCE_WEIGHT = 0.1  # [1/N^2]: a 5 N force error costs as a 5 cm base position error


def tangent_group_vector(nj: int, groups: dict[str, float]) -> np.ndarray:
    """(ndx,) one value per tangent component of a robot with nj joints, from a value per
    tangent group (every group of :data:`~borinot_jax.dynamics.state.TANGENT_GROUPS`)."""
    unknown = set(groups) - set(st.TANGENT_GROUPS)
    if unknown:
        raise ValueError(f"unknown tangent groups {sorted(unknown)}; expected {', '.join(st.TANGENT_GROUPS)}")
    return np.concatenate([np.full(n, groups[g]) for g, n in st.tangent_groups(nj).items()])


def rail_state_weights(nj: int, **overrides: float) -> np.ndarray:
    """(ndx,) state weights of a robot with nj joints: :data:`RAIL_STATE_GROUP_WEIGHTS` per
    tangent group, with ``overrides`` (group name -> weight)."""
    return tangent_group_vector(nj, {**RAIL_STATE_GROUP_WEIGHTS, **overrides})


@struct
class RailParams(MPCParams):
    """Traced data of a Rail-MPC.

    Attributes (besides reference, u_lb, u_ub):
      state_w: (ndx,) state weights Wx. control_w: (nu,) control weights Wu.
      control_ref: (nu,) control reference u_ref. terminal_factor: () terminal weight factor.
      force_w: (nc,) contact-force weights Wf per contact row (through contact phases).
      contacts: the plan's :class:`~borinot_jax.dynamics.contact.ContactModel` (static; None:
        free flight).
    """

    state_w: jax.Array
    control_w: jax.Array
    control_ref: jax.Array
    terminal_factor: jax.Array
    force_w: jax.Array | None = None
    contacts: Any = static_field(default=None)

    kind: ClassVar[ControllerKind] = ControllerKind.RAIL

    def node_data(self, cfg, times, ref_samples):
        return rail_data(cfg, self, times, ref_samples)


def rail_stacks(contacts=None) -> tuple[CostStack, CostStack]:
    """The (running, terminal) cost structure of a Rail-MPC (``contacts``: a ContactModel adds
    a ``force_<name>`` contact-force term per contact)."""
    names, residuals = ["track", "reg_control"], [make_residual("state"), make_residual("control")]
    for c in () if contacts is None else contacts.contacts:
        names.append(f"force_{c.name}")
        residuals.append(make_residual("contact_force", c.frame, contacts))
    running = CostStack(tuple(names), tuple(residuals))
    terminal = CostStack(("track",), (make_residual("state"),), terminal=True)
    return running, terminal


def rail_data(cfg: MPCConfig, p: RailParams, times, ref_samples):
    """Per-node cost data (see the module docstring) at the node times (N+1,)."""
    xr, _ = ref_samples
    N, nu = cfg.horizon, p.control_w.shape[0]
    u_ref = jnp.broadcast_to(p.control_ref, (N, nu))
    refs = {"track": xr[:N], "reg_control": u_ref}
    w = jnp.concatenate([p.state_w, p.control_w])
    if p.contacts is not None:  # each contact's planned force, with the step's packed contact state
        packed = pack_state(modes_at(p.reference, times).state)  # (N, packed size)
        forces = forces_at(p.reference, times[:N])
        for c in p.contacts.contacts:
            rows = p.contacts.rows(c.name)
            refs[f"force_{c.name}"] = jnp.concatenate([forces[:, rows], packed], axis=1)
            w = jnp.concatenate([w, p.force_w[rows]])
    w = jnp.broadcast_to(w, (N, w.shape[0]))
    running = CostData(refs, w, jnp.zeros(w.shape), jnp.zeros(w.shape))
    ndx = p.state_w.shape[0]
    terminal = CostData({"track": xr[N]}, p.state_w * p.terminal_factor, jnp.zeros(ndx), jnp.zeros(ndx))
    return running, terminal


def rail_mpc(model, xs_ref, us_ref, dt_ref: float, u_hover, *, horizon: int = 35, dt: float = 0.02, iterations: int = 1,
             state_weights=None, control_weight: float = RAIL_CONTROL_WEIGHT, control_ref: str = "hover",
             terminal_factor: float = 10.0, integrator: str = "euler", contact_plan=None,
             force_weight: float = RAIL_FORCE_WEIGHT, control_bounds=None) -> MPC:
    """Rail-MPC tracking an offline trajectory.

    Args:
      model: the robot model. xs_ref (M+1, nx), us_ref (M, nu): the offline trajectory at
        nodes of dt_ref [s]. u_hover: (nu,) hover controls (after the reference's end, and
        the fallback of a failed first tick).
      horizon, dt [s], iterations: N nodes of dt, solver iterations per tick.
      state_weights: (ndx,) Wx; default :func:`rail_state_weights` for the model's joints.
      control_weight: Wu = control_weight * ones(nu). control_ref: ``"hover"`` (u_ref =
        u_hover) or ``"zero"``. terminal_factor: terminal Wx multiplier.
      integrator: ``"euler"`` | ``"rk4"``.
      contact_plan: (ContactDynamics, modes (M,), forces (M, nc)) of a plan with contact
        phases (:meth:`~borinot_jax.missions.compile.CompiledMission.contact_plan`): the
        controller's problem gets the plan's contacts, each tick the plan's modes at its node
        times (:func:`~borinot_jax.mpc.reference.modes_at`) and the force terms above; None:
        free flight. force_weight: Wf [1/N^2] of every contact row.
      control_bounds: the plan's (u_lb, u_ub) (M, nu) per node (a mission's stage thrust
        bounds: :meth:`~borinot_jax.missions.compile.CompiledMission.control_bounds`), which
        the controller and the tracking controller keep besides the actuator bounds; None:
        the actuator bounds only.
    """
    if control_ref not in ("hover", "zero"):
        raise ValueError(f"unknown control_ref {control_ref!r}; expected 'hover' or 'zero'")
    cfg = MPCConfig(ControllerKind.RAIL, horizon, iterations, dt, integrator)
    dynamics, modes, forces = (None, None, None) if contact_plan is None else contact_plan
    contacts = None if dynamics is None else dynamics.contacts
    running, terminal = rail_stacks(contacts)
    u_hover = np.asarray(u_hover)
    u_ref = u_hover if control_ref == "hover" else np.zeros(model.nu)
    if state_weights is None:
        state_weights = rail_state_weights(model.nj)
    a = lambda v: jnp.asarray(v, model.dtype)  # noqa: E731
    force_w = None if contacts is None else a(force_weight * np.ones(contacts.nc))
    reference = make_reference(model, xs_ref, us_ref, dt_ref, u_hover, modes=modes, forces=forces,
                               control_bounds=control_bounds)
    params = RailParams(reference=reference,
                        **actuator_bounds(model), state_w=a(state_weights), control_w=a(control_weight * np.ones(model.nu)),
                        control_ref=a(u_ref), terminal_factor=a(terminal_factor), force_w=force_w, contacts=contacts)
    return MPC(cfg, template_problem(model, cfg, running, terminal, xs_ref[0], dynamics, params.reference.modes), params,
               u_hover)
