"""Rigid contacts (dynamics/contact.py) vs Crocoddyl, Pinocchio and central differences.

Crocoddyl's ``DifferentialActionModelContactFwdDynamics`` (``ContactModel3D/6D``, LOCAL and
LOCAL_WORLD_ALIGNED, Baumgarte gains), its Euler-integrated model and its
``ActionModelImpulseFwdDynamics`` are built on the same Pinocchio model (rotors from the
platform file, tests/crocoddyl_reference), on random states and controls; a prismatic rail is
checked against Pinocchio's constrained forward dynamics with the rail's five rows.
"""

import crocoddyl
import jax
import jax.numpy as jnp
import numpy as np
import pinocchio as pin
import pytest

from borinot_jax import dynamics as bd
from borinot_jax.dynamics import contact as bc

from .crocoddyl_reference import crocoddyl_models as cm
from .helpers import random_controls, random_states

EE, LINK1, BASE = "flying_arm_2__ee", "flying_arm_2__link1", "borinot__base_link"
DT = 0.01
N = 6
PIN_AXES = {"local": pin.LOCAL, "world": pin.LOCAL_WORLD_ALIGNED}

# name -> contacts as (frame, type, axes, Kp, Kd); the references are random placements.
CASES = {
    "point_local": [(EE, "point", "local", 0.0, 0.0)],
    "point_world_baumgarte": [(EE, "point", "world", 40.0, 7.0)],
    "placement_local_baumgarte": [(EE, "placement", "local", 30.0, 5.0)],
    "placement_world": [(EE, "placement", "world", 0.0, 0.0)],
    "two_points": [(EE, "point", "local", 10.0, 2.0), (LINK1, "point", "world", 20.0, 3.0)],
}


STEP_CASES = ("two_points", "placement_world")  # with the Euler step's Jacobians
AUTODIFF_CASES = ("two_points",)  # with forward mode through the solve (compile time)


def rel_err(a, b):
    a, b = np.asarray(a), np.asarray(b)
    return np.abs(a - b).max() / max(1.0, np.abs(b).max())


def _refs(seed, n):
    rng = np.random.default_rng(seed)
    return [pin.SE3(pin.Quaternion(rng.normal(size=4)).normalized().matrix(), rng.normal(size=3)) for _ in range(n)]


def ours(model, spec, refs):
    contacts = bc.ContactModel.of(model, *[(f, t, a) for f, t, a, _, _ in spec])
    state = bc.contact_state(contacts, True, position=np.stack([r.translation for r in refs]),
                             rotation=np.stack([r.rotation for r in refs]), gains=[(kp, kd) for *_, kp, kd in spec])
    return contacts, state


def crocoddyl_contact_models(desc, spec, refs):
    state, actuation = cm.state_and_actuation(desc)
    contacts = crocoddyl.ContactModelMultiple(state, actuation.nu)
    for k, ((frame, kind, axes, kp, kd), ref) in enumerate(zip(spec, refs, strict=True)):
        fid = desc.pin_model.getFrameId(frame)
        gains = np.array([kp, kd])
        if kind == "point":
            c = crocoddyl.ContactModel3D(state, fid, ref.translation, PIN_AXES[axes], actuation.nu, gains)
        else:
            c = crocoddyl.ContactModel6D(state, fid, ref, PIN_AXES[axes], actuation.nu, gains)
        contacts.addContact(f"c{k}", c)
    costs = crocoddyl.CostModelSum(state, actuation.nu)
    dam = crocoddyl.DifferentialActionModelContactFwdDynamics(state, actuation, contacts, costs, 0.0, True)
    return state, dam


@pytest.fixture(scope="module")
def batch(borinot_desc):
    X = random_states(borinot_desc.pin_model, N, seed=70, vel_scale=1.0)
    U = random_controls(6, 2, N, seed=71)
    return X, U


@pytest.fixture(scope="module")
def evaluated(borinot, batch):
    """case -> (contacts, state, ours at restitution 0, ours at 0.3) on the batch, from one
    compiled program per contact structure (contact state and restitution are traced data)."""
    X, U = batch
    out = {}
    for case, spec in CASES.items():
        contacts, state = ours(borinot, spec, _refs(sorted(CASES).index(case), len(spec)))

        def one(s, x, u, r, contacts=contacts, case=case):
            J, a0 = bc.contact_kinematics(borinot, contacts, s, x[: borinot.nq], x[borinot.nq :])
            out = dict(J=J, a0=a0, dynamics=bc.contact_dynamics_jacobians(borinot, contacts, s, x, u),
                       impulse=bc.impulse_step_jacobians(borinot, contacts, s, x, r))
            if case in AUTODIFF_CASES:
                out["autodiff"] = bc.contact_dynamics_jacobians(borinot, contacts, s, x, u, "autodiff")
                out["impulse_autodiff"] = bc.impulse_step_jacobians(borinot, contacts, s, x, r, "autodiff")
            if case in STEP_CASES:
                out["step_jac"] = bc.contact_step_jacobians(borinot, contacts, s, x, u, DT)
            return out

        run = jax.jit(jax.vmap(one, (None, 0, 0, None)))
        out[case] = (contacts, state, run(state, X, U, 0.0), run(state, X, U, 0.3))
    return out


@pytest.mark.parametrize("case", sorted(CASES))
def test_constrained_dynamics_and_forces_match_crocoddyl(borinot_desc, batch, evaluated, case):
    """Acceleration, forces and their (structured) derivatives vs the differential contact
    model; the Euler step and its Jacobians vs Crocoddyl's integrated model of it; the
    structured derivatives vs forward mode through the solve."""
    spec = CASES[case]
    _, _, res, _ = evaluated[case]
    X, U = batch
    _, dam = crocoddyl_contact_models(borinot_desc, spec, _refs(sorted(CASES).index(case), len(spec)))
    iam = crocoddyl.IntegratedActionModelEuler(dam, DT)
    data, idata = dam.createData(), iam.createData()
    a, f, Fa_x, Fa_u, dfx, dfu = res["dynamics"]
    if case in AUTODIFF_CASES:  # structured (default) = forward mode through the whole KKT solve
        for ours_, ref in zip(res["dynamics"], res["autodiff"], strict=True):
            assert rel_err(ours_, ref) < 1e-10, case
    for k, (x, u) in enumerate(zip(X, U, strict=True)):
        dam.calc(data, x, u)
        dam.calcDiff(data, x, u)
        assert rel_err(a[k], data.xout) < 1e-10, case
        assert rel_err(f[k], data.pinocchio.lambda_c) < 1e-10, case
        assert rel_err(Fa_x[k], data.Fx) < 1e-8, case
        assert rel_err(Fa_u[k], data.Fu) < 1e-8, case
        assert rel_err(dfx[k], data.df_dx) < 1e-8, case
        assert rel_err(dfu[k], data.df_du) < 1e-8, case
        if case not in STEP_CASES:
            continue
        xn, Fx, Fu = (J[k] for J in res["step_jac"])
        iam.calc(idata, x, u)
        iam.calcDiff(idata, x, u)
        # relative to the state's size: joint velocities of 100-300 rad/s after a random step
        # differ by 3e-11 on some hosts (rounding of a dt x a product; seen in CI)
        assert np.abs(bd.difference(idata.xnext, xn)).max() < 1e-12 * max(1.0, np.abs(xn).max()), case
        assert rel_err(Fx, idata.Fx) < 1e-8, case
        assert rel_err(Fu, idata.Fu) < 1e-8, case
    # the forces hold the constraint: J a + a0 = 0
    assert np.abs(np.einsum("kij,kj->ki", res["J"], a) + res["a0"]).max() < 1e-9


@pytest.mark.parametrize("case", sorted(CASES))
def test_impact_map_matches_crocoddyl(borinot_desc, batch, evaluated, case):
    """The impact map vs Crocoddyl's impulse model at restitution 0 (values, Fx, dF/dx); at
    restitution 0.3 the values (Crocoddyl's derivatives leave out the restitution term: its
    dv+/dv is I - M^-1 J^T D^-1 J for any r) and the post-impact velocity; the structured
    derivatives vs forward mode through the map at both."""
    spec = CASES[case]
    _, _, res0, res3 = evaluated[case]
    X, _ = batch
    st, _ = cm.state_and_actuation(borinot_desc)
    impulses = crocoddyl.ImpulseModelMultiple(st)
    for k, (frame, kind, axes, *_) in enumerate(spec):
        fid = borinot_desc.pin_model.getFrameId(frame)
        make = crocoddyl.ImpulseModel3D if kind == "point" else crocoddyl.ImpulseModel6D
        impulses.addImpulse(f"i{k}", make(st, fid, PIN_AXES[axes]))
    for r, res in ((0.0, res0), (0.3, res3)):
        x_plus, Fx, F, dF = res["impulse"]
        if case in AUTODIFF_CASES:  # structured (default) = forward mode through the whole map, any r
            for ours_, ref in zip(res["impulse"], res["impulse_autodiff"], strict=True):
                assert rel_err(ours_, ref) < 1e-10, (case, r)
        iam = crocoddyl.ActionModelImpulseFwdDynamics(st, impulses, crocoddyl.CostModelSum(st, 0), r, 0.0, True)
        data = iam.createData()
        for k, x in enumerate(X):
            iam.calc(data, x, np.zeros(0))
            iam.calcDiff(data, x, np.zeros(0))
            assert np.abs(bd.difference(data.xnext, x_plus[k])).max() < 1e-11, case  # v+ of order 1-10
            assert rel_err(F[k], data.pinocchio.impulse_c) < 1e-10, case
            if r == 0.0:
                assert rel_err(Fx[k], data.Fx) < 1e-8, case
                assert rel_err(dF[k], data.df_dx) < 1e-8, case
        # after the impact the active rows move at -r times their speed before
        before = np.einsum("kij,kj->ki", res["J"], X[:, 9:])
        after = np.einsum("kij,kj->ki", res["J"], x_plus[:, 9:])
        assert np.abs(after + r * before).max() < 1e-9


def test_a_rail_is_a_placement_contact_with_one_row_released(borinot, borinot_desc, batch):
    """A vertical rail holding the base's orientation and horizontal position (5 rows),
    against Pinocchio's constrained forward dynamics on those five rows."""
    contacts = bc.ContactModel.of(borinot, (BASE, "placement", "world"))
    X, U = batch
    pm = borinot_desc.pin_model
    pd = pm.createData()
    B = np.asarray(bd.actuation_matrix(borinot))
    fid = pm.getFrameId(BASE)

    def on_rail(x, u):
        state = bc.rail_state(contacts, BASE, 2, bc.contact_state_at(borinot, contacts, x[:9]))
        return bc.contact_dynamics(borinot, contacts, state, x, u)

    A, Fs = jax.jit(jax.vmap(on_rail))(X, U)
    for x, u, a, f in zip(X, U, A, Fs, strict=True):
        q, v = x[:9], x[9:]
        pin.computeAllTerms(pm, pd, q, v)
        pin.forwardKinematics(pm, pd, q, v, np.zeros(pm.nv))
        pin.updateFramePlacements(pm, pd)
        J6 = pin.getFrameJacobian(pm, pd, fid, pin.LOCAL_WORLD_ALIGNED)
        acc = pin.getFrameAcceleration(pm, pd, fid, pin.LOCAL)
        R = pd.oMf[fid].rotation
        gamma = np.concatenate([R @ acc.linear, R @ acc.angular])
        rows = [0, 1, 3, 4, 5]
        a_ref = pin.forwardDynamics(pm, pd, q, v, B @ u, J6[rows], gamma[rows], 0.0)
        assert rel_err(a, a_ref) < 1e-10
        assert rel_err(np.asarray(f)[rows], pd.lambda_c) < 1e-10
        assert f[2] == 0.0  # the released row carries no force
        # the base neither turns nor leaves the rail: only the vertical (world) motion is free
        assert np.abs((J6 @ np.asarray(a) + gamma)[rows]).max() < 1e-9


def test_released_contacts_give_the_free_dynamics(borinot, batch):
    contacts = bc.ContactModel.of(borinot, (EE, "placement", "world"), (LINK1, "point"))
    state = bc.contact_state(contacts, active=False)
    X, U = batch
    a, f = jax.jit(jax.vmap(lambda x, u: bc.contact_dynamics(borinot, contacts, state, x, u)))(X, U)
    a_free = jax.jit(jax.vmap(lambda x, u: bd.acceleration(borinot, x, u)))(X, U)
    assert rel_err(a, a_free) < 1e-12
    assert np.all(f == 0.0)
    steps = jax.jit(jax.vmap(lambda x, u: (bc.contact_step(borinot, contacts, state, x, u, DT),
                                           bd.euler_step(borinot, x, u, DT))))
    x_c, x_free = steps(X, U)
    assert np.abs(jax.vmap(bd.difference)(x_free, x_c)).max() < 1e-12
    # a per-contact schedule: the EE held, LINK1 released
    st = bc.contact_state(contacts, active=[1.0, 0.0])
    np.testing.assert_array_equal(np.asarray(st.active), [1.0] * 6 + [0.0] * 3)


def test_contact_derivatives_match_central_differences(tree):
    """On the random tree (every joint type), a contact step with Baumgarte terms: its
    structured Fx, Fu and force Jacobians vs central differences on the tangent space (Euler;
    the RK4 chain rule, ``derivatives.rk4_step_jacobians_of``, is the free dynamics', checked
    against Crocoddyl in test_step_derivatives)."""
    leaf = tree.frame_names[-1]
    contacts = bc.ContactModel.of(tree, (leaf, "point", "world"))
    rng = np.random.default_rng(9)
    x = bd.integrate(bd.zero_state(tree.nq - 7), jnp.asarray(0.3 * rng.normal(size=tree.ndx)))
    u = jnp.asarray(rng.uniform(1.0, 8.0, tree.nu))
    state = bc.contact_state_at(tree, contacts, x[: tree.nq], gains=(25.0, 4.0))
    state = state.replace(position=state.position + 0.01)  # a position error for Baumgarte
    xn = bc.contact_step(tree, contacts, state, x, u, DT)

    def step_and_force(dx, du):
        y = bd.integrate(x, dx)
        return (bd.difference(xn, bc.contact_step(tree, contacts, state, y, u + du, DT)),
                bc.contact_forces(tree, contacts, state, y, u + du))

    zx, zu = jnp.zeros(tree.ndx), jnp.zeros(tree.nu)
    _, Fx, Fu = jax.jit(lambda: bc.contact_step_jacobians(tree, contacts, state, x, u, DT))()
    _, dfx, dfu = jax.jit(lambda: bc.contact_force_jacobians(tree, contacts, state, x, u))()
    eps = 1e-6
    fd = jax.jit(lambda dx, du: jax.tree_util.tree_map(lambda a, b: (a - b) / (2 * eps),
                                                       step_and_force(dx, du), step_and_force(-dx, -du)))
    cx = [fd(e, zu) for e in jnp.eye(tree.ndx) * eps]
    cu = [fd(zx, e) for e in jnp.eye(tree.nu) * eps]
    for i, (Jx, Ju) in enumerate(((Fx, Fu), (dfx, dfu))):
        assert rel_err(Jx, np.stack([c[i] for c in cx], axis=1)) < 1e-6
        assert rel_err(Ju, np.stack([c[i] for c in cu], axis=1)) < 1e-6


def test_contact_declarations_are_checked(borinot):
    with pytest.raises(ValueError, match="unique"):
        bc.ContactModel.of(borinot, (EE, "point"), (EE, "placement"))
    with pytest.raises(ValueError, match="unknown"):
        bc.ContactModel.of(borinot, (EE, "line"))
    contacts = bc.ContactModel.of(borinot, (EE, "point"))
    with pytest.raises(ValueError, match="placement contact"):
        bc.rail_state(contacts, EE, 2, bc.contact_state(contacts))
    with pytest.raises(ValueError, match="active"):
        bc.contact_state(contacts, active=[1.0, 0.0])
    with pytest.raises(KeyError, match="declared"):
        contacts.rows("foot")
