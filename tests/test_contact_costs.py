"""Contact-force residuals (costs/residuals/contact.py) vs Crocoddyl's.

Crocoddyl's ``ResidualModelContactForce`` and ``ResidualModelContactFrictionCone`` (with its
``FrictionCone``) inside a ``DifferentialActionModelContactFwdDynamics`` on the same robot,
contacts and random states/controls: residual values and Jacobians (the rows of the KKT
force derivatives), the cone's matrix and bounds. Finite differences of both kinds are in
tests/test_missions.py (every kind has a case there).
"""

import crocoddyl
import jax
import jax.numpy as jnp
import numpy as np
import pinocchio as pin
import pytest

from borinot_jax.costs import residuals as rs
from borinot_jax.costs.residuals.contact import cone_matrix, surface_rotation
from borinot_jax.dynamics import contact as bc

from .crocoddyl_reference import crocoddyl_models as cm
from .helpers import random_controls, random_states
from .test_contact_dynamics import EE, LINK1, PIN_AXES, _refs, rel_err

pytestmark = pytest.mark.timeout(900)
N = 4
# contact sets with independent rows (8 dofs): two point contacts; one placement
SPECS = {"two_points": [(EE, "point", "world", 20.0, 5.0), (LINK1, "point", "local", 10.0, 3.0)],
         "placement": [(EE, "placement", "local", 10.0, 3.0)]}
MU, NORMAL = 0.7, np.array([-1.0, 0.2, 0.3])
F_REF = {3: np.array([-4.0, 0.5, 1.0]), 6: np.array([1.0, -2.0, 3.0, 0.1, 0.2, -0.3])}


def test_the_cone_is_crocoddyls():
    R = surface_rotation(NORMAL)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-14)
    np.testing.assert_allclose(R[:, 2], NORMAL / np.linalg.norm(NORMAL), atol=1e-14)
    for inner in (True, False):
        cone = crocoddyl.FrictionCone(R, MU, 4, inner, 2.0, 50.0)
        mu = MU * np.cos(np.pi / 4) if inner else MU
        np.testing.assert_allclose(cone_matrix(mu, R), cone.A, atol=1e-14)
        np.testing.assert_allclose(np.concatenate([np.full(4, -np.inf), [2.0]]), cone.lb)
        np.testing.assert_allclose(np.concatenate([np.zeros(4), [50.0]]), cone.ub)


@pytest.mark.parametrize("case", sorted(SPECS))
def test_contact_force_and_friction_cone_match_crocoddyl(borinot_desc, borinot, case):
    SPEC = SPECS[case]
    dims = {frame: 3 if kind == "point" else 6 for frame, kind, *_ in SPEC}
    refs = _refs(3, len(SPEC))
    contacts = bc.ContactModel.of(borinot, *[(f, t, a) for f, t, a, _, _ in SPEC])
    state = bc.contact_state(contacts, True, position=np.stack([r.translation for r in refs]),
                             rotation=np.stack([r.rotation for r in refs]), gains=[(kp, kd) for *_, kp, kd in SPEC])
    np_state = jax.tree_util.tree_map(np.asarray, state)
    R = surface_rotation(NORMAL)
    mu_eff = MU * np.cos(np.pi / 4)
    terms = {}
    for frame, *_ in SPEC:
        fid = borinot.frame_id(frame)
        force = rs.make_residual("contact_force", fid, contacts)
        cone = rs.make_residual("friction_cone", fid, contacts)
        terms[f"force@{frame}"] = (force, force.with_contact_state(F_REF[dims[frame]], np_state))
        terms[f"cone@{frame}"] = (cone, cone.with_contact_state(np.concatenate([[mu_eff], R.ravel()]), np_state))

    # theirs: the same contacts and the residuals as cost terms of the differential model
    cstate, actuation = cm.state_and_actuation(borinot_desc)
    cc = crocoddyl.ContactModelMultiple(cstate, actuation.nu)
    costs = crocoddyl.CostModelSum(cstate, actuation.nu)
    for k, ((frame, kind, axes, kp, kd), ref) in enumerate(zip(SPEC, refs, strict=True)):
        fid = borinot_desc.pin_model.getFrameId(frame)
        gains = np.array([kp, kd])
        if kind == "point":
            cc.addContact(f"c{k}", crocoddyl.ContactModel3D(cstate, fid, ref.translation, PIN_AXES[axes], actuation.nu, gains))
        else:
            cc.addContact(f"c{k}", crocoddyl.ContactModel6D(cstate, fid, ref, PIN_AXES[axes], actuation.nu, gains))
        nc = 3 if kind == "point" else 6
        fref = pin.Force(np.concatenate([F_REF[nc], np.zeros(6 - nc)]))
        res_f = crocoddyl.ResidualModelContactForce(cstate, fid, fref, nc, actuation.nu)
        res_c = crocoddyl.ResidualModelContactFrictionCone(cstate, fid, crocoddyl.FrictionCone(R, MU, 4, True), actuation.nu)
        costs.addCost(f"force@{frame}", crocoddyl.CostModelResidual(cstate, res_f), 1.0)
        costs.addCost(f"cone@{frame}", crocoddyl.CostModelResidual(cstate, res_c), 1.0)
    dam = crocoddyl.DifferentialActionModelContactFwdDynamics(cstate, actuation, cc, costs, 0.0, True)
    data = dam.createData()

    X = random_states(borinot_desc.pin_model, N, seed=80, vel_scale=1.0)
    U = random_controls(6, 2, N, seed=81)
    run = jax.jit(jax.vmap(lambda x, u: {name: (res(borinot, x, u, jnp.asarray(ref)), res.jacobians(borinot, x, u, jnp.asarray(ref)))
                                         for name, (res, ref) in terms.items()}))
    ours = run(jnp.asarray(X), jnp.asarray(U))
    for k, (x, u) in enumerate(zip(X, U, strict=True)):
        dam.calc(data, x, u)
        dam.calcDiff(data, x, u)
        for name in terms:
            theirs = data.costs.costs[name].residual
            value, (r, Rx, Ru) = (jax.tree_util.tree_map(lambda a, k=k: np.asarray(a[k]), ours[name]))
            assert rel_err(value, theirs.r) < 1e-10, name
            assert rel_err(r, theirs.r) < 1e-10, name
            assert rel_err(Rx, theirs.Rx) < 1e-8, name
            assert rel_err(Ru, theirs.Ru) < 1e-8, name


def test_a_released_contact_has_no_force(borinot):
    contacts = bc.ContactModel.of(borinot, (EE, "point", "world"))
    fid = borinot.frame_id(EE)
    res = rs.make_residual("contact_force", fid, contacts)
    released = jax.tree_util.tree_map(np.asarray, bc.contact_state(contacts, False))
    ref = jnp.asarray(res.with_contact_state(np.array([1.0, 2.0, 3.0]), released))
    x = jnp.zeros(borinot.nq + borinot.nv).at[6].set(1.0)
    r = res(borinot, x, jnp.full(borinot.nu, 3.0), ref)
    np.testing.assert_allclose(r, -np.array([1.0, 2.0, 3.0]), atol=1e-12)  # f = 0 off contact
    neutral = res(borinot, x, jnp.full(borinot.nu, 3.0), jnp.asarray(res.neutral_ref(borinot)))
    assert np.all(np.isfinite(neutral))


def test_a_contact_kind_needs_the_problem_contacts(borinot):
    with pytest.raises(ValueError, match="contact model"):
        rs.make_residual("contact_force", borinot.frame_id(EE))
    contacts = bc.ContactModel.of(borinot, (EE, "point", "world"))
    with pytest.raises(ValueError, match="exactly one declared contact"):
        rs.make_residual("friction_cone", borinot.frame_id(LINK1), contacts)
