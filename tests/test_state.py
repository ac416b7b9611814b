"""The state manifold: integrate/difference and their Jacobians vs Pinocchio and FD."""

import jax
import jax.numpy as jnp
import numpy as np
import pinocchio as pin
import pytest

from borinot_jax import dynamics as bd

from .helpers import random_states


@pytest.fixture(scope="module")
def samples(borinot_desc):
    pm = borinot_desc.pin_model
    X0 = random_states(pm, 40, seed=10)
    X1 = random_states(pm, 40, seed=11)
    rng = np.random.default_rng(12)
    DX = rng.normal(size=(40, 2 * pm.nv))
    w = DX[:, 3:6]
    DX[:, 3:6] = w / np.linalg.norm(w, axis=1, keepdims=True) * rng.uniform(0.0, 3.0, (40, 1))  # angles < pi
    DX[::4, 3:6] *= 1e-7  # exercise the small-angle branches
    return pm, X0, X1, DX


def test_integrate_difference_match_pinocchio(samples):
    pm, X0, X1, DX = samples
    nq = pm.nq
    xi = jax.jit(jax.vmap(bd.integrate))(X0, DX)
    d = jax.jit(jax.vmap(bd.difference))(X0, X1)
    for k in range(len(X0)):
        q_ref = pin.integrate(pm, X0[k, :nq], DX[k, : pm.nv])
        # quaternions are equal up to sign; Pinocchio keeps the input's hemisphere, as we do
        np.testing.assert_allclose(xi[k, :nq], q_ref, atol=1e-12)
        np.testing.assert_allclose(xi[k, nq:], X0[k, nq:] + DX[k, pm.nv :], atol=1e-14)
        np.testing.assert_allclose(d[k, : pm.nv], pin.difference(pm, X0[k, :nq], X1[k, :nq]), atol=1e-12)
        np.testing.assert_allclose(d[k, pm.nv :], X1[k, nq:] - X0[k, nq:], atol=1e-14)


def test_difference_inverts_integrate(samples):
    _, X0, _, DX = samples
    back = jax.vmap(lambda x, dx: bd.difference(x, bd.integrate(x, dx)))(X0, DX)
    np.testing.assert_allclose(back, DX, atol=1e-11)


def test_jacobians_match_pinocchio(samples):
    pm, X0, X1, DX = samples
    nq, nv = pm.nq, pm.nv
    Jx, Jdx = jax.jit(jax.vmap(bd.jintegrate))(X0, DX)
    J0, J1 = jax.jit(jax.vmap(bd.jdifference))(X0, X1)
    for k in range(len(X0)):
        q, dq = X0[k, :nq], DX[k, :nv]
        np.testing.assert_allclose(Jx[k, :nv, :nv], pin.dIntegrate(pm, q, dq, pin.ARG0), atol=1e-10)
        np.testing.assert_allclose(Jdx[k, :nv, :nv], pin.dIntegrate(pm, q, dq, pin.ARG1), atol=1e-7)
        np.testing.assert_allclose(J0[k, :nv, :nv], pin.dDifference(pm, q, X1[k, :nq], pin.ARG0), atol=1e-9)
        np.testing.assert_allclose(J1[k, :nv, :nv], pin.dDifference(pm, q, X1[k, :nq], pin.ARG1), atol=1e-9)
        for J in (Jx, Jdx, J1):
            np.testing.assert_array_equal(J[k, nv:, nv:], np.eye(nv))
        np.testing.assert_array_equal(J0[k, nv:, nv:], -np.eye(nv))


def _fd_jacobian(f, x, dim, eps=1e-6):
    """Central finite differences of a tangent-valued f around x (x (+) eps e_i)."""
    cols = []
    for i in range(dim):
        e = np.zeros(dim)
        e[i] = eps
        cols.append((np.asarray(f(bd.integrate(x, e))) - np.asarray(f(bd.integrate(x, -e)))) / (2 * eps))
    return np.stack(cols, axis=1)


def test_jacobians_match_finite_differences(samples):
    _, X0, X1, DX = samples
    for k in range(3):
        x0, x1, dx = jnp.array(X0[k]), jnp.array(X1[k]), jnp.array(DX[k])
        y = bd.integrate(x0, dx)
        Jx, Jdx = bd.jintegrate(x0, dx)
        np.testing.assert_allclose(Jx, _fd_jacobian(lambda x: bd.difference(y, bd.integrate(x, dx)), x0, 16), atol=1e-7)
        J0, J1 = bd.jdifference(x0, x1)
        np.testing.assert_allclose(J0, _fd_jacobian(lambda x: bd.difference(x, x1), x0, 16), atol=1e-7)
        np.testing.assert_allclose(J1, _fd_jacobian(lambda x: bd.difference(x0, x), x1, 16), atol=1e-7)
        fd_dx = np.stack(
            [(np.asarray(bd.difference(y, bd.integrate(x0, dx + e))) - np.asarray(bd.difference(y, bd.integrate(x0, dx - e)))) / 2e-6
             for e in 1e-6 * np.eye(16)], axis=1)
        np.testing.assert_allclose(Jdx, fd_dx, atol=1e-7)
