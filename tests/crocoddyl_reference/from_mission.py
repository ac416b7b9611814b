"""A validated free-flight mission -> a Crocoddyl ``ShootingProblem`` of Crocoddyl's own classes.

The independent reference of the mission campaign against Crocoddyl: the same mission
(:class:`~borinot_jax.missions.MissionSpec`, from ``missions.load_mission``) solved by both
solvers. Only the spec's numbers and the robot description are shared; dynamics, actuation,
integration, residuals and activations are Crocoddyl's (built as in :mod:`.crocoddyl_models`).
The warm start is our mission's own (``compile_mission``'s, unpadded).

Conventions matched (``borinot_jax/costs/cost.py``, ``borinot_jax/missions/compile.py``)
----------------------------------------------------------------------------------------

- **Cost.** Ours: J = sum_k dt_k * a(r(x_k, u_k)) + a_N(r_N(x_N)), a(r) = 1/2 sum_i w_i
  (r_i - clip(r_i, lb_i, ub_i))^2 with w = weight * activation_weights. Crocoddyl's
  ``CostModelResidual`` is weight * activation(r) with ``ActivationModel(Weighted)Quad`` =
  1/2 sum w_i r_i^2 and ``ActivationModel(Weighted)QuadraticBarrier`` = 1/2 sum w_i
  (r_i - clip)^2 (the same 1/2), ``IntegratedActionModelEuler`` multiplies the running cost
  (and its derivatives) by dt and leaves the terminal cost (``calc(data, x)``) unscaled: the
  same J, term by term.
- **Nodes.** Every running node of a stage carries the stage's terms (the mission's
  ``defaults`` merged with the stage's own); a zero-duration waypoint stage is one node (of
  duration dt: its terms are priced dt * a, like any running node) taken from the next
  stage; a zero-duration last stage has no running node (its terms reach the terminal node
  only). The terminal node carries ``spec.terminal`` (the last stage's terms with the
  terminal overrides, control terms dropped). All running nodes have dt = ``spec.dt``; our
  bucket padding (dt = 0 nodes, no cost, identity step) is not built here.
- **References.** A ``control`` term with ref None is referenced to the hover controls
  ``u_hover`` (``compile_mission``'s minimum-norm hover at x0, or the argument).
- **Bounds.** Per node, the robot's actuator bounds with a stage's ``thrust_bounds_n`` on
  its nodes' rotor thrusts (``compile.control_bounds``).

Residual kinds (ours -> Crocoddyl's)
------------------------------------

=======================  ================================================================
``state``                ``ResidualModelState(x_ref)``: x (-) x_ref (pinocchio difference)
``control``              ``ResidualModelControl(u_ref)``
``frame_placement``      ``ResidualModelFramePlacement``: log6(M_ref^-1 M)
``frame_translation``    ``ResidualModelFrameTranslation``: p - p_ref (world)
``frame_rotation``       ``ResidualModelFrameRotation``: log3(R_ref^T R)
``frame_velocity``       ``ResidualModelFrameVelocity(LOCAL)`` (linear, angular)
``frame_velocity_world`` :class:`FrameVelocityWorldAligned` (**): the LOCAL_WORLD_ALIGNED twist
``joint_position``       ``ResidualModelState`` (ndx) with x_ref's joints at the reference
                         and zero activation weights (bounds -inf/inf) off the joint rows:
                         Crocoddyl has no joint-position residual; barrier ->
                         ``ActivationModel(Weighted)QuadraticBarrier``
``joint_velocity``       likewise on the joint-velocity rows
``com_position``         ``ResidualModelCoMPosition`` (*)
``centroidal_momentum``  ``ResidualModelCentroidalMomentum`` (*) (**: on the terminal node)
=======================  ================================================================

(*) Crocoddyl's ``DifferentialActionModelFreeFwdDynamics`` without armature runs ABA and
never computes the centre of mass or the centroidal momentum on running nodes: those
residuals read stale (zero) Pinocchio data (measured: r = -ref at every state). Setting a zero
armature switches it to its ``computeAllTerms`` + Cholesky path (the same dynamics, which also
fills com, Jcom, hg, Ag); it is set only on the nodes of a mission with such a term. The
contact-force kinds (``contact_force``, ``friction_cone``) need contacts: missions with
``contacts`` are refused.

Workarounds (Python subclasses of Crocoddyl's abstract classes; ``strict=True`` refuses them
with NotImplementedError instead), each where Crocoddyl 3.2.1 / Pinocchio 4.0.0 price our cost
right but differentiate it wrong (measured against central differences of Crocoddyl's own cost):

- ``frame_velocity_world``: ``pinocchio.getFrameVelocityDerivatives(..., LOCAL_WORLD_ALIGNED)``
  (which ``ResidualModelFrameVelocity`` calls) returns a wrong dv/dq (error ~ 100 % of its
  size on Borinot's end effector; LOCAL and WORLD are right): :class:`FrameVelocityWorldAligned`
  computes the value with Pinocchio and Rx from the LOCAL derivatives by the product rule,
  d(R v)/dq = R (dv/dq - [v]x J_ang).
- ``centroidal_momentum`` on the terminal node: the terminal ``calcDiff(x)`` of the free
  dynamics does not compute the centroidal derivatives (Rx ~ 10 % off):
  :class:`TerminalWithRunningDerivatives` evaluates a terminal node's derivatives through the
  differential model's ``calc/calcDiff(x, u)`` (any u: a terminal cost has no control term).

Not worked around: Pinocchio 4.0.0's ``dDifference`` / ``Jlog6`` (behind Crocoddyl's
``ResidualModelState`` and ``ResidualModelFramePlacement`` Jacobians) loses accuracy for
rotation angles in about [1.6e-4, 1.6e-3] rad (2.6e-5 absolute off central differences at
1.6e-4 rad with a 1 m translation; ours stays at 1e-9): near an optimum, where base rotations
are that small, Crocoddyl's gradients differ from ours by ~1e-7 relative (hover's optimum:
2.7e-7), while the costs agree to round-off.

Integrators. ``euler``: ``IntegratedActionModelEuler`` (ours is Crocoddyl's semi-implicit
Euler). ``rk4``: Crocoddyl's ``IntegratedActionModelRK`` integrates the *cost* too (a
quadrature of l over the step's RK stages; measured 15x dt * l(x, u) at a random state), ours
prices dt * l(x_k, u_k) whatever the integrator. A rk4 running node is therefore
:class:`RK4WithEulerCost`, a Python action model of two Crocoddyl models: the dynamics
(x_next, Fx, Fu) of a cost-free ``IntegratedActionModelRK`` and the cost (l, its gradients
and Gauss-Newton Hessians) of an ``IntegratedActionModelEuler`` with the node's terms (dt *
differential cost).
"""

from __future__ import annotations

import crocoddyl
import numpy as np
import pinocchio as pin

from .crocoddyl_models import activation, control_bounds, integrated_model, shooting_problem, state_and_actuation

#: The residual kinds this translator builds (the others raise NotImplementedError).
SUPPORTED_KINDS = ("state", "control", "frame_placement", "frame_translation", "frame_rotation", "frame_velocity",
                   "frame_velocity_world", "joint_position", "joint_velocity", "com_position", "centroidal_momentum")
#: Kinds that need Crocoddyl's armature path of the free forward dynamics (module doc, (*)).
NEEDS_ALL_TERMS = ("com_position", "centroidal_momentum")


class RK4WithEulerCost(crocoddyl.ActionModelAbstract):
    """A running node with RK4 dynamics and our cost dt * l(x, u) (see the module doc).

    ``dynamics``: a cost-free ``IntegratedActionModelRK``; ``cost``: an
    ``IntegratedActionModelEuler`` of the same dt carrying the node's costs.
    """

    def __init__(self, dynamics, cost):
        crocoddyl.ActionModelAbstract.__init__(self, dynamics.state, dynamics.nu, cost.nr)
        self.dynamics, self.cost = dynamics, cost
        self.u_lb, self.u_ub = dynamics.u_lb, dynamics.u_ub

    def createData(self):
        return _RK4WithEulerCostData(self)

    def calc(self, data, x, u=None):
        if u is None:  # as a terminal node: no step
            self.cost.calc(data.cost_data, x)
            data.xnext = x
        else:
            self.dynamics.calc(data.dynamics_data, x, u)
            self.cost.calc(data.cost_data, x, u)
            data.xnext = data.dynamics_data.xnext
        data.cost = data.cost_data.cost

    def calcDiff(self, data, x, u=None):
        c = data.cost_data
        if u is None:
            self.cost.calcDiff(c, x)
        else:
            self.dynamics.calcDiff(data.dynamics_data, x, u)
            self.cost.calcDiff(c, x, u)
            data.Fx, data.Fu = data.dynamics_data.Fx, data.dynamics_data.Fu
            data.Lu, data.Lxu, data.Luu = c.Lu, c.Lxu, c.Luu
        data.Lx, data.Lxx = c.Lx, c.Lxx


class _RK4WithEulerCostData(crocoddyl.ActionDataAbstract):
    def __init__(self, model):
        crocoddyl.ActionDataAbstract.__init__(self, model)
        self.dynamics_data = model.dynamics.createData()
        self.cost_data = model.cost.createData()


class TerminalWithRunningDerivatives(crocoddyl.ActionModelAbstract):
    """A terminal node (cost a(r(x)), no step) whose derivatives come from the differential
    model's running ``calc/calcDiff(x, u)`` at a fixed u (module doc, workarounds)."""

    def __init__(self, differential, u):
        crocoddyl.ActionModelAbstract.__init__(self, differential.state, differential.nu, differential.costs.nr)
        self.differential, self.u = differential, np.asarray(u, float)

    def createData(self):
        return _TerminalWithRunningDerivativesData(self)

    def calc(self, data, x, u=None):
        self.differential.calc(data.differential, x)
        data.cost, data.xnext = data.differential.cost, x

    def calcDiff(self, data, x, u=None):
        d = data.differential
        self.differential.calc(d, x, self.u)
        self.differential.calcDiff(d, x, self.u)
        data.Lx, data.Lxx = d.Lx, d.Lxx


class _TerminalWithRunningDerivativesData(crocoddyl.ActionDataAbstract):
    def __init__(self, model):
        crocoddyl.ActionDataAbstract.__init__(self, model)
        self.differential = model.differential.createData()


class FrameVelocityWorldAligned(crocoddyl.ResidualModelAbstract):
    """A frame's twist with world-aligned axes minus a reference (6: linear, angular), with
    Jacobians from Pinocchio's LOCAL velocity derivatives (module doc, workarounds).

    Keeps its own Pinocchio data (it recomputes the kinematics at x in calc and calcDiff).
    """

    def __init__(self, state, frame_id: int, ref, nu: int):
        crocoddyl.ResidualModelAbstract.__init__(self, state, 6, nu, True, True, False)
        self.frame_id, self.ref = frame_id, np.asarray(ref, float).reshape(6)
        self.pin_model = state.pinocchio
        self.pin_data = self.pin_model.createData()

    def calc(self, data, x, u=None):
        m, d = self.pin_model, self.pin_data
        pin.forwardKinematics(m, d, x[: m.nq], x[m.nq :])
        data.r = pin.getFrameVelocity(m, d, self.frame_id, pin.LOCAL_WORLD_ALIGNED).vector - self.ref

    def calcDiff(self, data, x, u=None):
        m, d, nv = self.pin_model, self.pin_data, self.pin_model.nv
        pin.computeForwardKinematicsDerivatives(m, d, x[: m.nq], x[m.nq :], np.zeros(nv))
        pin.updateFramePlacements(m, d)
        dv_dq, J = pin.getFrameVelocityDerivatives(m, d, self.frame_id, pin.LOCAL)  # dv/dv = J (LOCAL)
        v = pin.getFrameVelocity(m, d, self.frame_id, pin.LOCAL)
        R = d.oMf[self.frame_id].rotation
        Rx = np.zeros((6, 2 * nv))
        Rx[:3, :nv] = R @ (dv_dq[:3] - pin.skew(v.linear) @ J[3:])
        Rx[3:, :nv] = R @ (dv_dq[3:] - pin.skew(v.angular) @ J[3:])
        Rx[:3, nv:], Rx[3:, nv:] = R @ J[:3], R @ J[3:]
        data.Rx = Rx


def _joint_rows_term(state, nu, x_ref_base, t, spec, desc, velocity: bool):
    """``joint_position`` / ``joint_velocity`` as a full-state residual with the other rows off."""
    m = desc.pin_model
    nj, nv, ndx = m.nq - 7, m.nv, state.ndx
    if m.nv - 6 != nj:
        raise NotImplementedError(f"term {t.name!r} ({t.kind}): joints with nq != nv (a continuous or spherical "
                                  "joint) have no tangent row equal to q - q_ref")
    ref = np.asarray(t.ref, float).reshape(nj)
    x_ref = np.array(x_ref_base, float)
    rows = slice(nv + 6, nv + 6 + nj) if velocity else slice(6, 6 + nj)
    if velocity:
        x_ref[m.nq + 6 :] = ref
    else:
        x_ref[7 : m.nq] = ref
    w = np.zeros(ndx)
    w[rows] = 1.0 if t.act_weights is None else np.asarray(t.act_weights, float).reshape(nj)
    if t.lb is None and t.ub is None:
        lb = ub = np.zeros(ndx)
    else:  # barrier: bounds on the residual (q - ref); the other rows are never outside
        lb, ub = np.full(ndx, -np.inf), np.full(ndx, np.inf)
        lb[rows] = -np.inf if t.lb is None else np.asarray(t.lb, float).reshape(nj)
        ub[rows] = np.inf if t.ub is None else np.asarray(t.ub, float).reshape(nj)
    return crocoddyl.ResidualModelState(state, x_ref, nu), activation(w, lb, ub, ndx)


def _term(state, nu, t, spec, desc, u_hover, strict: bool = False):
    """(name, Crocoddyl residual, activation, weight) of one TermSpec."""
    m = desc.pin_model
    if t.kind not in SUPPORTED_KINDS:
        raise NotImplementedError(f"term {t.name!r}: residual kind {t.kind!r} has no Crocoddyl translation here "
                                  f"(supported: {', '.join(SUPPORTED_KINDS)})")
    fid = None
    if t.frame is not None:
        if not m.existFrame(t.frame):
            raise ValueError(f"term {t.name!r}: frame {t.frame!r} not in the robot's Pinocchio model")
        fid = m.getFrameId(t.frame)
    ref = None if t.ref is None else np.asarray(t.ref, float)
    if t.kind in ("joint_position", "joint_velocity"):
        res, act = _joint_rows_term(state, nu, spec.x0, t, spec, desc, t.kind == "joint_velocity")
        return t.name, res, act, float(t.weight)
    if t.kind == "state":
        res = crocoddyl.ResidualModelState(state, ref, nu)
    elif t.kind == "control":
        res = crocoddyl.ResidualModelControl(state, np.asarray(u_hover, float) if ref is None else ref)
    elif t.kind == "frame_placement":
        res = crocoddyl.ResidualModelFramePlacement(state, fid, pin.XYZQUATToSE3(ref), nu)  # ref: p, quat xyzw
    elif t.kind == "frame_translation":
        res = crocoddyl.ResidualModelFrameTranslation(state, fid, ref, nu)
    elif t.kind == "frame_rotation":
        R = pin.XYZQUATToSE3(np.concatenate([np.zeros(3), ref])).rotation
        res = crocoddyl.ResidualModelFrameRotation(state, fid, R, nu)
    elif t.kind == "frame_velocity":
        res = crocoddyl.ResidualModelFrameVelocity(state, fid, pin.Motion(ref), pin.LOCAL, nu)
    elif t.kind == "frame_velocity_world":
        if strict:
            raise NotImplementedError(f"term {t.name!r} (frame_velocity_world): Crocoddyl's ResidualModelFrameVelocity "
                                      "with LOCAL_WORLD_ALIGNED has a wrong dr/dq (Pinocchio 4.0.0's "
                                      "getFrameVelocityDerivatives); strict=False uses FrameVelocityWorldAligned")
        res = FrameVelocityWorldAligned(state, fid, ref, nu)
    elif t.kind == "com_position":
        res = crocoddyl.ResidualModelCoMPosition(state, ref, nu)
    elif t.kind == "centroidal_momentum":
        res = crocoddyl.ResidualModelCentroidalMomentum(state, ref, nu)
    else:  # pragma: no cover (SUPPORTED_KINDS)
        raise AssertionError(t.kind)
    nr = res.nr
    if t.lb is not None or t.ub is not None:
        if t.kind not in ("joint_position", "joint_velocity"):
            raise NotImplementedError(f"term {t.name!r}: a barrier on {t.kind!r}")
    w = np.ones(nr) if t.act_weights is None else np.asarray(t.act_weights, float).reshape(nr)
    return t.name, res, activation(w, np.zeros(nr), np.zeros(nr), nr), float(t.weight)


def node_bounds(spec, desc) -> tuple[np.ndarray, np.ndarray]:
    """(u_lb, u_ub) (N, nu) of the running nodes: the robot's, with the stages' thrust bounds."""
    lb, ub = control_bounds(desc)
    nr = len(desc.rotors)
    los, his = [], []
    for st in spec.stages:
        lo, hi = lb.copy(), ub.copy()
        if st.thrust_bounds is not None:
            lo[:nr], hi[:nr] = st.thrust_bounds
        los += [lo] * st.nodes
        his += [hi] * st.nodes
    return np.array(los).reshape(-1, lb.size), np.array(his).reshape(-1, lb.size)


def _cost_sum(state, nu, terms):
    costs = crocoddyl.CostModelSum(state, nu)
    for name, res, act, weight in terms:
        costs.addCost(name, crocoddyl.CostModelResidual(state, act, res), weight)
    return costs


def crocoddyl_problem(spec, u_hover=None, *, mission=None, strict: bool = False):
    """(crocoddyl.ShootingProblem, xs_init, us_init) of a free-flight mission.

    Args:
      spec: a :class:`~borinot_jax.missions.MissionSpec` (``missions.load_mission``).
      u_hover: (nu,) the hover controls of ``control`` terms referenced to hover (default:
        the compiled mission's, our minimum-norm hover at x0).
      mission: the mission's :class:`~borinot_jax.missions.compile.CompiledMission`, when
        already compiled (its warm start and hover controls are used); default
        ``compile_mission(spec, bucket=1)``.
      strict: only Crocoddyl's own model classes: refuse (NotImplementedError) what needs a
        workaround of this module (rk4, ``frame_velocity_world``, a terminal
        ``centroidal_momentum``; module doc).

    Returns:
      the problem (``spec.n_nodes`` running models and a terminal one) and our mission's
      warm start, unpadded: n_nodes + 1 states and n_nodes controls (lists of arrays).

    Raises:
      NotImplementedError: a mission with ``contacts``, or a term Crocoddyl cannot price as
        we do (named).
    """
    if spec.contacts or any(st.contacts for st in spec.stages):
        names = ", ".join(c.name for c in spec.contacts)
        raise NotImplementedError(f"mission {spec.name!r} declares contacts ({names}): only free-flight missions "
                                  "are translated")
    desc = spec.robot.description
    integrator = str(spec.integrator)
    if integrator not in ("euler", "rk4"):
        raise NotImplementedError(f"integrator {integrator!r}")
    if integrator == "rk4" and strict:
        raise NotImplementedError("integrator rk4: Crocoddyl's IntegratedActionModelRK integrates the cost over the RK "
                                  "stages, ours prices dt * l(x_k, u_k); strict=False uses RK4WithEulerCost")
    momentum = [t.name for t in spec.terminal if t.kind == "centroidal_momentum"]
    if strict and momentum:
        raise NotImplementedError(f"terminal term {momentum[0]!r} (centroidal_momentum): Crocoddyl's terminal "
                                  "calcDiff(x) leaves its derivatives stale; strict=False uses "
                                  "TerminalWithRunningDerivatives")
    if mission is None:
        from borinot_jax.missions import compile_mission

        mission = compile_mission(spec, bucket=1, u_hover=u_hover)
    u_hover = np.asarray(mission.u_hover if u_hover is None else u_hover, float)

    state, actuation = state_and_actuation(desc)
    nu, nv = actuation.nu, desc.pin_model.nv
    running = []
    for st in spec.stages:
        for _ in range(st.nodes):  # fresh models per node (a campaign may edit one node)
            running.append([_term(state, nu, t, spec, desc, u_hover, strict) for t in st.terms])
    terminal = [_term(state, nu, t, spec, desc, u_hover, strict) for t in spec.terminal]
    n = spec.n_nodes
    assert len(running) == n
    x0 = np.asarray(spec.x0, float)
    dt = [float(spec.dt)] * n
    lb, ub = node_bounds(spec, desc)
    used = [t.kind for st in spec.stages if st.nodes for t in st.terms] + [t.kind for t in spec.terminal]
    all_terms = any(k in NEEDS_ALL_TERMS for k in used)

    def finish(iam):  # Crocoddyl's computeAllTerms path where com / hg are priced (module doc, (*))
        if all_terms:
            iam.differential.armature = np.zeros(nv)
        return iam

    if integrator == "euler":
        built, _, _ = shooting_problem(desc, x0, dt, running, terminal, "euler")
        run_models = [finish(m) for m in built.runningModels]
        for k, m in enumerate(run_models):
            m.u_lb, m.u_ub = lb[k], ub[k]
        term_model = finish(built.terminalModel)
    else:
        run_models = []
        for k, terms in enumerate(running):
            dyn = finish(integrated_model(desc, dt[k], "rk4", None, state, actuation))
            cost = finish(integrated_model(desc, dt[k], "euler", _cost_sum(state, nu, terms), state, actuation))
            dyn.u_lb, dyn.u_ub = lb[k], ub[k]
            run_models.append(RK4WithEulerCost(dyn, cost))
        term_model = finish(integrated_model(desc, 0.0, "euler", _cost_sum(state, nu, terminal), state, actuation))
    if momentum:
        term_model = TerminalWithRunningDerivatives(term_model.differential, u_hover)
    problem = crocoddyl.ShootingProblem(x0, run_models, term_model)

    xs, us = mission.trim(mission.xs_init, mission.us_init)
    return problem, [np.array(x, float) for x in xs], [np.array(u, float) for u in us]
