"""Missions against Crocoddyl: the same mission spec built as our Problem and, independently,
as a Crocoddyl ShootingProblem of Crocoddyl's own classes (``crocoddyl_reference.from_mission``).

- the cost of every bundled free-flight mission, node by node, at our warm start and at
  random trajectories around it (one pushing the joints through their barrier limits);
- the per-node cost gradients and Gauss-Newton Hessians (Crocoddyl's ``calcDiff``);
- the dynamics and bounds (Crocoddyl's rollout of our warm-start controls, per-node bounds);
- a hand-written mission with every free-flight residual kind, activation weights, barriers
  on joint positions and rates, a waypoint, stage thrust bounds and RK4;
- hover solved by both solvers from the same warm start: the same optimum.

Our side uses one compiled structure for all bundled missions (all bundled slots, 256-node
bucket, the test suite's shared program of ``helpers.solve_bundled``): one compile of the cost
derivatives and one of the solver. Padding nodes (dt = 0) cost nothing; the padded states
repeat the last one, so our terminal node sees Crocoddyl's.
"""

import functools
import textwrap

import crocoddyl
import jax
import numpy as np
import pinocchio as pin
import pytest

from borinot_jax import missions, solvers
from borinot_jax.costs.derivatives import cost_derivatives
from borinot_jax.problem import rollout

from .crocoddyl_reference.from_mission import crocoddyl_problem, node_bounds
from .helpers import solve_bundled

BUNDLED = missions.bundled_missions()
SPECS = {name: missions.load_mission(name) for name in BUNDLED}
FREE_FLIGHT = sorted(name for name, s in SPECS.items() if not s.contacts)
TRAJECTORIES = ("warm_start", "perturbed", "beyond_limits")

COST_RTOL = 1e-9
GRAD_RTOL = 1e-8


@jax.jit
def _our_derivatives(problem, xs, us):
    return cost_derivatives(problem.cost, problem.params, problem.dynamics, xs, us, problem.dt)


_our_rollout = jax.jit(rollout)


@functools.cache
def _union_slots():
    return missions.union_slots(SPECS.values())  # helpers.solve_bundled's


@functools.cache
def _compiled(name):
    """The mission compiled as the suite's shared structure, and its Crocoddyl problem (of
    Crocoddyl's own model classes only: no bundled mission needs a workaround)."""
    spec = SPECS[name]
    m = missions.compile_mission(spec, bucket=256, extra_slots=_union_slots())
    return m, crocoddyl_problem(spec, mission=m, strict=True)


def _pad(m, xs, us):
    """Our padded trajectory from an unpadded one (padding repeats the last state, hover controls)."""
    N = m.problem.horizon
    xs, us = np.asarray(xs), np.asarray(us)
    return (np.concatenate([xs, np.repeat(xs[-1:], N + 1 - len(xs), 0)]),
            np.concatenate([us, np.repeat(np.asarray(m.u_hover)[None], N - len(us), 0)]))


def _trajectory(pin_model, xs0, us0, u_lb, u_ub, kind, seed=0):
    """(xs, us) unpadded: the warm start, or a random trajectory around it."""
    xs0, us0 = np.array(xs0), np.array(us0)
    if kind == "warm_start":
        return xs0, us0
    rng = np.random.default_rng(seed)
    nq, nv = pin_model.nq, pin_model.nv
    nj = nv - 6
    scale = np.concatenate([[0.3] * 3, [0.3] * 3, [0.4] * nj, [0.5] * 3, [0.8] * 3, [1.0] * nj])
    xs = []
    for k, x in enumerate(xs0):
        dx = scale * rng.normal(size=2 * nv)
        q = pin.integrate(pin_model, x[:nq], dx[:nv])
        if kind == "beyond_limits":  # sweep the joints through +-1.5 / +-2.93 rad (the barriers)
            q[7:] = np.array([2.0, 3.3])[:nj] * np.sin(0.05 * k + np.arange(nj))
        xs.append(np.concatenate([q, x[nq:] + dx[nv:]]))
    us = us0 + rng.normal(size=us0.shape) * np.where(np.arange(us0.shape[1]) < us0.shape[1] - nj, 2.0, 0.5)
    return np.array(xs), np.clip(us, u_lb, u_ub)


def _compare(m, cp, xs, us):
    """Relative differences (cost, per-node cost, gradients, Hessians) ours vs Crocoddyl's."""
    n = m.n_nodes
    total = cp.calc(list(xs), list(us))
    cp.calcDiff(list(xs), list(us))
    d = jax.tree_util.tree_map(np.asarray, _our_derivatives(m.problem, *_pad(m, xs, us)))
    ours = float(np.sum(d.l) + d.l_T)
    rd, td = cp.runningDatas, cp.terminalData
    croc = {
        "l": np.array([rd[k].cost for k in range(n)] + [td.cost]),
        "lx": np.array([rd[k].Lx for k in range(n)] + [td.Lx]),
        "lu": np.array([rd[k].Lu for k in range(n)]),
        "lxx": np.array([rd[k].Lxx for k in range(n)] + [td.Lxx]),
        "lxu": np.array([rd[k].Lxu for k in range(n)]),
        "luu": np.array([rd[k].Luu for k in range(n)]),
    }
    mine = {
        "l": np.concatenate([d.l[:n], [d.l_T]]),
        "lx": np.concatenate([d.lx[:n], d.lx_T[None]]),
        "lu": d.lu[:n],
        "lxx": np.concatenate([d.lxx[:n], d.lxx_T[None]]),
        "lxu": d.lxu[:n],
        "luu": d.luu[:n],
    }
    out = {"cost": abs(ours - total) / abs(total)}
    for key in croc:  # relative to the quantity's largest entry over the trajectory
        out[key] = float(np.max(np.abs(mine[key] - croc[key])) / max(np.max(np.abs(croc[key])), 1e-300))
    # the padding nodes are exactly neutral
    assert np.all(d.l[n:] == 0) and np.all(d.lx[n:] == 0) and np.all(d.lu[n:] == 0)
    return total, ours, out


def _state_error(pin_model, xa, xb):
    nq = pin_model.nq
    return max(float(np.max(np.abs(np.concatenate([pin.difference(pin_model, a[:nq], b[:nq]), b[nq:] - a[nq:]]))))
               for a, b in zip(xa, xb, strict=True))


@pytest.mark.timeout(1200)
@pytest.mark.parametrize("name", FREE_FLIGHT)
def test_cost_and_gradients_equal_crocoddyl(name):
    m, (cp, xs0, us0) = _compiled(name)
    assert cp.T == m.n_nodes == len(us0) and len(xs0) == m.n_nodes + 1
    pm = m.spec.robot.description.pin_model
    lb, ub = m.control_bounds()
    for kind in TRAJECTORIES:
        xs, us = _trajectory(pm, xs0, us0, lb, ub, kind, seed=len(name))
        total, ours, rel = _compare(m, cp, xs, us)
        assert total > 0
        assert rel["cost"] <= COST_RTOL, (kind, total, ours, rel)
        assert rel["l"] <= COST_RTOL, (kind, rel)  # node by node
        for key in ("lx", "lu", "lxx", "lxu", "luu"):
            assert rel[key] <= GRAD_RTOL, (kind, key, rel)


def test_barrier_limits_are_exercised():
    """The beyond-limits trajectory is priced by the joint barriers (else the test above
    would not check them) and the warm start is not."""
    m, (cp, xs0, us0) = _compiled("hover")
    lb, ub = m.control_bounds()
    xs, us = _trajectory(m.spec.robot.description.pin_model, xs0, us0, lb, ub, "beyond_limits")
    assert np.abs(xs[:, 7]).max() > 1.6 and np.abs(xs[:, 8]).max() > 3.0

    def barrier_cost(xs, us):
        cp.calc(list(xs), list(us))
        return sum(d.differential.costs.costs["limits_state"].cost for d in cp.runningDatas)

    assert barrier_cost(xs, us) > 1.0 and barrier_cost(xs0, us0) == 0.0


@pytest.mark.timeout(1200)
@pytest.mark.parametrize("name", FREE_FLIGHT)
def test_dynamics_and_bounds_equal_crocoddyl(name):
    """Crocoddyl's rollout of the warm-start controls (with noise) is ours; same bounds."""
    m, (cp, xs0, us0) = _compiled(name)
    lb, ub = m.control_bounds()
    cl, cu = node_bounds(m.spec, m.spec.robot.description)
    np.testing.assert_array_equal(cl, lb)
    np.testing.assert_array_equal(cu, ub)
    for k, model in enumerate(cp.runningModels):
        np.testing.assert_array_equal(model.u_lb, lb[k])
        np.testing.assert_array_equal(model.u_ub, ub[k])
    rng = np.random.default_rng(1)
    us = np.clip(np.array(us0) + 0.05 * rng.normal(size=np.shape(us0)), lb, ub)
    theirs = cp.rollout(list(us))
    mine = np.asarray(_our_rollout(m.problem, _pad(m, xs0, us)[1]))[: m.n_nodes + 1]
    assert _state_error(m.spec.robot.description.pin_model, theirs, mine) < 1e-9


ALL_KINDS = """
name: all_kinds
robot: borinot
dt_s: 0.02
integrator: rk4
initial_state: {base_position_m: [0.1, -0.2, 1.0], base_orientation_rpy_deg: [5, -10, 30], joints_rad: [0.3, -0.5],
                base_linear_velocity_mps: [0.2, 0, -0.1]}
defaults:
  reg_state: {kind: state, weight: 0.5,
              activation_weights: {base_position: [1, 2, 3], joints: {flying_arm_2__j_bl_link1: 4},
                                   joint_velocities: 0.5}}
  reg_control: {kind: control, weight: 0.02, ref: hover, activation_weights: {thrusts: 10, torques: [1, 2]}}
  limits: {kind: joint_position, weight: 50, activation: barrier, ref_rad: [0.1, 0.0],
           lower_rad: {flying_arm_2__j_bl_link1: -0.4}, upper_rad: [0.6, 1.0]}
stages:
  - name: go
    duration_s: 0.3
    costs:
      ee: {kind: frame_translation, frame: flying_arm_2__ee, weight: 300, position_m: [0.5, 0, 0.6],
           activation_weights: [1, 0.5, 2]}
      ee_twist: {kind: frame_velocity_world, frame: flying_arm_2__ee, weight: 20, linear_mps: [0.5, 0, 0],
                 activation_weights: {linear: [1, 1, 1], angular: 0.1}}
      com: {kind: com_position, weight: 100, position_m: [0.3, 0, 1.1]}
  - name: wp
    duration_s: 0
    kind: task
    costs:
      pose: {kind: frame_placement, frame: flying_arm_2__link1, weight: 400, position_m: [0.3, 0.1, 1.2],
             orientation_rpy_deg: [10, 20, 30], activation_weights: {position: 2, orientation: [1, 0.5, 0.2]}}
      tilt: {kind: frame_rotation, frame: borinot__base_link, weight: 80,
             orientation_quat_xyzw: [0, 0.2588190451, 0, 0.9659258263]}
      reg_control: {ref: {thrusts_n: 3.0, torques_nm: [0.2, -0.1]}}
  - name: hold
    duration_s: 0.2
    kind: task
    thrust_bounds_n: [0.5, 12]
    costs:
      momentum: {kind: centroidal_momentum, weight: 5, linear_kgmps: [1, 0, 0], angular_kgm2ps: [0, 0.1, 0]}
      rates: {kind: joint_velocity, weight: 3, activation: barrier, lower_radps: -0.5, upper_radps: 0.5}
      link_twist: {kind: frame_velocity, frame: flying_arm_2__link2, weight: 7, angular_radps: [0, 1, 0]}
      reg_state: null
terminal:
  costs:
    pose_end: {kind: frame_placement, frame: borinot__base_link, weight: 1000, position_m: [0.5, 0, 1.5]}
    knee: {kind: joint_position, weight: 10, ref_rad: {flying_arm_2__j_link1_link2: 0.7}}
initial_guess: {controls: reference, states: rollout}
"""


@pytest.mark.timeout(1200)
def test_every_free_flight_kind_and_rk4(tmp_path, borinot):
    """A mission with every free-flight residual kind (frames of the limb too), activation
    weights, joint barriers with one-sided bounds, a waypoint, stage thrust bounds, RK4 and a
    rollout warm start: cost, gradients, Hessians, dynamics and bounds equal Crocoddyl's."""
    f = tmp_path / "all_kinds.yaml"
    f.write_text(textwrap.dedent(ALL_KINDS))
    spec = missions.load_mission(f)
    kinds = {t.kind for st in spec.stages for t in st.terms} | {t.kind for t in spec.terminal}
    assert kinds == {"state", "control", "frame_placement", "frame_translation", "frame_rotation", "frame_velocity",
                     "frame_velocity_world", "joint_position", "joint_velocity", "com_position", "centroidal_momentum"}
    assert [s.nodes for s in spec.stages] == [15, 1, 9]
    m = missions.compile_mission(spec, borinot, bucket=1)
    cp, xs0, us0 = crocoddyl_problem(spec, mission=m)
    pm = spec.robot.description.pin_model
    lb, ub = m.control_bounds()
    assert lb[16, 0] == 0.5 and ub[16, 0] == 12.0 and lb[0, 0] == 0.0
    for k, model in enumerate(cp.runningModels):
        np.testing.assert_array_equal(model.u_lb, lb[k])
        np.testing.assert_array_equal(model.u_ub, ub[k])
    # our warm start is a rollout of our RK4 dynamics: Crocoddyl's RK4 rollout of its controls
    assert _state_error(pm, cp.rollout(us0), xs0) < 1e-10
    for kind in TRAJECTORIES:
        xs, us = _trajectory(pm, xs0, us0, lb, ub, kind, seed=7)
        total, ours, rel = _compare(m, cp, xs, us)
        assert rel["cost"] <= COST_RTOL and rel["l"] <= COST_RTOL, (kind, total, ours, rel)
        for key in ("lx", "lu", "lxx", "lxu", "luu"):
            assert rel[key] <= GRAD_RTOL, (kind, key, rel)
    # the centre of mass and the momentum are really priced (Crocoddyl's armature path)
    cp.calc(list(xs0), list(us0))
    for k, name in ((0, "com"), (20, "momentum")):
        costs = cp.runningDatas[k].cost_data.differential.costs.costs
        assert np.linalg.norm(costs[name].residual.r) > 0.1, name


def test_contact_missions_are_refused(tmp_path):
    with pytest.raises(NotImplementedError, match="contacts"):
        crocoddyl_problem(SPECS["perch"])
    f = tmp_path / "all_kinds.yaml"
    f.write_text(textwrap.dedent(ALL_KINDS))
    with pytest.raises(NotImplementedError, match="rk4"):  # strict: Crocoddyl's own classes only
        crocoddyl_problem(missions.load_mission(f), strict=True)
    f.write_text(textwrap.dedent(ALL_KINDS).replace("integrator: rk4", "integrator: euler"))
    with pytest.raises(NotImplementedError, match="centroidal_momentum"):  # terminal 'momentum'
        crocoddyl_problem(missions.load_mission(f), strict=True)


def _central_differences(fn, pin_model, x, h=1e-6):
    """d fn(x (+) dx) / d dx at 0 by central differences (columns: the tangent dx)."""
    nq, nv = pin_model.nq, pin_model.nv

    def plus(dx):
        return np.concatenate([pin.integrate(pin_model, x[:nq], dx[:nv]), x[nq:] + dx[nv:]])

    return np.array([(fn(plus(e)) - fn(plus(-e))) / (2 * h) for e in h * np.eye(2 * nv)]).T


def test_reference_defects_behind_the_workarounds(borinot_desc):
    """What from_mission works around (or documents), measured on Crocoddyl 3.2.1 / Pinocchio
    4.0.0 (pinned): if one of these stops failing, its workaround can go."""
    from .crocoddyl_reference.crocoddyl_models import state_and_actuation

    pm = borinot_desc.pin_model
    pd = pm.createData()
    rng = np.random.default_rng(0)
    q = pin.randomConfiguration(pm, -np.ones(pm.nq), np.ones(pm.nq))
    x = np.concatenate([q, rng.normal(size=pm.nv)])
    ee = pm.getFrameId("flying_arm_2__ee")

    # 1. getFrameVelocityDerivatives(LOCAL_WORLD_ALIGNED): a wrong dv/dq (LOCAL is right)
    for rf, wrong in ((pin.LOCAL, False), (pin.LOCAL_WORLD_ALIGNED, True)):
        pin.computeForwardKinematicsDerivatives(pm, pd, x[: pm.nq], x[pm.nq :], np.zeros(pm.nv))
        dv_dq = pin.getFrameVelocityDerivatives(pm, pd, ee, rf)[0]

        def velocity(y, rf=rf):
            pin.forwardKinematics(pm, pd, y[: pm.nq], y[pm.nq :])
            pin.updateFramePlacements(pm, pd)
            return pin.getFrameVelocity(pm, pd, ee, rf).vector

        err = np.abs(dv_dq - _central_differences(velocity, pm, x)[:, : pm.nv]).max()
        assert (err > 0.1) if wrong else (err < 1e-7), (rf, err)

    # 2. the free dynamics without armature never computes the centre of mass
    state, actuation = state_and_actuation(borinot_desc)
    for armature, stale in ((None, True), (np.zeros(pm.nv), False)):
        costs = crocoddyl.CostModelSum(state, actuation.nu)
        costs.addCost("com", crocoddyl.CostModelResidual(state, crocoddyl.ResidualModelCoMPosition(state, np.zeros(3),
                                                                                                 actuation.nu)), 1.0)
        dam = crocoddyl.DifferentialActionModelFreeFwdDynamics(state, actuation, costs)
        if armature is not None:
            dam.armature = armature
        data = dam.createData()
        dam.calc(data, x, np.ones(actuation.nu))
        r = data.costs.costs["com"].residual.r
        assert np.allclose(r, 0.0) == stale
        if not stale:
            np.testing.assert_allclose(r, pin.centerOfMass(pm, pm.createData(), x[: pm.nq]), atol=1e-12)

    # 3. Pinocchio's Jlog6 (dDifference) off for rotations of ~2.5e-4 rad; ours is not
    import jax.numpy as jnp

    from borinot_jax.dynamics import state as bstate

    x0 = np.zeros(pm.nq + pm.nv)
    x0[6] = 1.0
    y = x0.copy()
    y[:3] = [0.3, -0.2, 0.93]
    y[3:7] = pin.Quaternion(pin.exp3(np.array([-1.5e-4, -1.0e-4, 1.5e-4]))).coeffs()
    fd = _central_differences(lambda z: np.concatenate([pin.difference(pm, x0[: pm.nq], z[: pm.nq]), z[pm.nq :]]),
                              pm, y)
    ours = np.asarray(bstate.jdifference(jnp.asarray(x0), jnp.asarray(y))[1])
    theirs = pin.dDifference(pm, x0[: pm.nq], y[: pm.nq], pin.ARG1)
    assert np.abs(ours - fd).max() < 1e-8
    assert np.abs(theirs - fd[: pm.nv, : pm.nv]).max() > 1e-6


@pytest.mark.timeout(1200)
def test_hover_same_optimum_as_crocoddyl(borinot):
    """Both solvers from our warm start: Box-FDDP (max_iter 200) and Crocoddyl's
    SolverBoxFDDP (th_stop 5e-5, as ours) reach the same cost."""
    m, sol, xs, us = solve_bundled("hover", borinot)  # the suite's shared compiled solver
    cp, cxs, cus = crocoddyl_problem(m.spec, mission=m)
    croc = crocoddyl.SolverBoxFDDP(cp)
    croc.th_stop = 5e-5
    converged = croc.solve(cxs, cus, 200, False)
    assert converged and int(sol.status) == solvers.Status.CONVERGED, (converged, int(sol.status))
    assert abs(float(sol.cost) - croc.cost) <= 1e-6 * croc.cost, (float(sol.cost), croc.cost)
    # the same trajectory too, and our cost of Crocoddyl's solution is its own
    assert _state_error(m.spec.robot.description.pin_model, croc.xs, xs) < 1e-5
    assert np.max(np.abs(np.array(croc.us) - us)) < 1e-4
    assert abs(int(sol.iterations) - (croc.iter + 1)) <= 1, (int(sol.iterations), croc.iter)
    _, _, rel = _compare(m, cp, np.array(croc.xs), np.array(croc.us))
    assert rel["cost"] <= COST_RTOL, rel
    # at an optimum the base rotations are ~1e-4 rad, where Pinocchio's Jlog6 loses digits
    # (test_reference_defects_behind_the_workarounds): measured 2.7e-7 here
    assert rel["lx"] <= 1e-6 and rel["lu"] <= GRAD_RTOL, rel
