"""SO(3)/SE(3) algebra against Pinocchio, autodiff and algebraic identities."""

import jax
import jax.numpy as jnp
import numpy as np
import pinocchio as pin
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from borinot_jax.dynamics import spatial as sp

ANGLES = [0.0, 1e-9, 1e-5, 5e-3, 0.05, 0.2, 1.0, 2.5, 3.1]


def twists(n=80, seed=0):
    """Random twists whose rotation angles span ANGLES (Taylor branches and closed forms)."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n):
        nu = rng.normal(size=6)
        w = rng.normal(size=3)
        nu[3:] = w / np.linalg.norm(w) * ANGLES[k % len(ANGLES)]
        out.append(nu)
    return np.array(out)


NU = twists()
exp6_b = jax.jit(jax.vmap(sp.exp6))
log6_b = jax.jit(jax.vmap(sp.log6))
jexp6_b = jax.jit(jax.vmap(sp.jexp6))
jlog6_b = jax.jit(jax.vmap(sp.jlog6_of))


def jexp6_autodiff(nu):
    """Reference right Jacobian: d/dd log6(exp6(nu)^-1 exp6(nu + d)) at d = 0."""
    R0, p0 = sp.exp6(nu)

    def f(d):
        return sp.log6(*sp.se3_inv_compose(R0, p0, *sp.exp6(nu + d)))

    return jax.jacfwd(f)(jnp.zeros(6))


def test_exp6_log6_match_pinocchio():
    R, p = exp6_b(NU)
    logs = log6_b(R, p)
    for k, nu in enumerate(NU):
        M = pin.exp6(pin.Motion(nu))
        np.testing.assert_allclose(R[k], M.rotation, atol=1e-14)
        np.testing.assert_allclose(p[k], M.translation, atol=1e-14)
        np.testing.assert_allclose(logs[k], pin.log6(M).vector, atol=1e-12)
        np.testing.assert_allclose(logs[k], nu, atol=1e-12)  # angles < pi: log is the inverse


def test_jexp6_matches_autodiff_and_pinocchio():
    J = jexp6_b(NU)
    J_ad = jax.jit(jax.vmap(jexp6_autodiff))(NU)
    np.testing.assert_allclose(J, J_ad, atol=1e-11)
    # Pinocchio's Jexp6 loses accuracy below ~0.1 rad (3e-8 at 1e-3 rad; ours matches autodiff
    # there), so compare with it only at larger angles.
    for k, nu in enumerate(NU):
        if np.linalg.norm(nu[3:]) >= 0.2:
            np.testing.assert_allclose(J[k], pin.Jexp6(pin.Motion(nu)), atol=1e-12)


def test_jlog6_and_so3_jacobians_match_pinocchio():
    Jl = jlog6_b(NU)
    J3 = jax.jit(jax.vmap(sp.jexp3))(NU[:, 3:])
    Jl3 = jax.jit(jax.vmap(sp.jlog3_of))(NU[:, 3:])
    for k, nu in enumerate(NU):
        M = pin.exp6(pin.Motion(nu))
        np.testing.assert_allclose(Jl[k], pin.Jlog6(M), atol=1e-10)
        np.testing.assert_allclose(J3[k], pin.Jexp3(nu[3:]), atol=1e-12)
        np.testing.assert_allclose(Jl3[k], pin.Jlog3(M.rotation), atol=1e-12)
    np.testing.assert_allclose(jnp.einsum("nij,njk->nik", Jl, jexp6_b(NU)), np.broadcast_to(np.eye(6), Jl.shape), atol=1e-10)


def test_quaternions_match_pinocchio():
    rng = np.random.default_rng(1)
    qs = rng.normal(size=(50, 4))
    qs /= np.linalg.norm(qs, axis=1, keepdims=True)
    R = jax.vmap(sp.quat_to_rot)(qs)
    back = jax.vmap(sp.rot_to_quat)(R)
    for k, q in enumerate(qs):
        Rp = pin.Quaternion(q[3], q[0], q[1], q[2]).matrix()
        np.testing.assert_allclose(R[k], Rp, atol=1e-14)
        assert min(np.abs(back[k] - q).max(), np.abs(back[k] + q).max()) < 1e-14
    w = rng.normal(size=(50, 3))
    np.testing.assert_allclose(jax.vmap(sp.quat_to_rot)(jax.vmap(sp.quat_exp)(w)), jax.vmap(sp.exp3)(w), atol=1e-13)


def test_rot_to_quat_near_pi():
    """Shepperd's method stays exact for rotations close to pi about any axis."""
    for axis in np.eye(3).tolist() + [[1.0, 1.0, 0.0], [1.0, -2.0, 3.0]]:
        a = np.array(axis) / np.linalg.norm(axis)
        w = a * (np.pi - 1e-7)
        R = pin.exp3(w)
        w_back = np.asarray(sp.log3(jnp.array(R)))
        np.testing.assert_allclose(pin.exp3(w_back), R, atol=1e-12)


def test_derivatives_finite_at_identity():
    g = jax.grad(lambda w: jnp.sum(sp.log3(sp.exp3(w)) ** 2))(jnp.zeros(3))
    assert np.all(np.isfinite(g))
    J = jax.jacfwd(lambda nu: sp.log6(*sp.exp6(nu)))(jnp.zeros(6))
    np.testing.assert_allclose(J, np.eye(6), atol=1e-14)
    Jr = jax.jacrev(lambda nu: sp.log6(*sp.exp6(nu)))(jnp.zeros(6))
    np.testing.assert_allclose(Jr, np.eye(6), atol=1e-14)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-3.0, 3.0), min_size=6, max_size=6), st.floats(0.0, 3.1))
def test_log6_inverts_exp6(values, angle):
    nu = np.array(values)
    w = nu[3:]
    nu[3:] = w / np.linalg.norm(w) * angle if np.linalg.norm(w) > 1e-6 else 0.0
    R, p = sp.exp6(jnp.array(nu))
    np.testing.assert_allclose(sp.log6(R, p), nu, atol=1e-9)


@pytest.mark.parametrize("angle", [1e-4, 0.3, 2.0])
def test_float32_exp_log(angle):
    nu = np.array([0.3, -0.2, 0.1, 0.0, 0.0, angle], np.float32)
    R, p = sp.exp6(jnp.array(nu))
    assert R.dtype == jnp.float32
    np.testing.assert_allclose(sp.log6(R, p), nu, atol=2e-6)


def test_se3_inverse_and_twist_transforms_are_inverse_pairs():
    rng = np.random.default_rng(7)
    R = sp.exp3(jnp.asarray(rng.normal(size=3)))
    p = jnp.asarray(rng.normal(size=3))
    Ri, pi = sp.se3_inverse(R, p)
    Rc, pc = sp.se3_compose(R, p, Ri, pi)
    np.testing.assert_allclose(Rc, np.eye(3), atol=1e-14)
    np.testing.assert_allclose(pc, np.zeros(3), atol=1e-14)
    v, w = jnp.asarray(rng.normal(size=3)), jnp.asarray(rng.normal(size=3))
    v2, w2 = sp.motion_to_child(R, p, *sp.motion_to_parent(R, p, v, w))
    np.testing.assert_allclose(v2, v, atol=1e-14)
    np.testing.assert_allclose(w2, w, atol=1e-14)
    # against Pinocchio's SE3 action on a Motion
    M = pin.SE3(np.asarray(R), np.asarray(p))
    np.testing.assert_allclose(np.concatenate(sp.motion_to_parent(R, p, v, w)),
                               M.act(pin.Motion(np.asarray(v), np.asarray(w))).vector, atol=1e-14)
