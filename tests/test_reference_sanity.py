"""Guards on the reference stack itself: a broken pin/crocoddyl pair must fail loudly here.

The crocoddyl 3.2.1 wheels are built against pin 4.0.0; with pin 4.1 installed beside them
Crocoddyl silently ignores gravity (and returns NaN in frame residuals, or segfaults).
"""

import crocoddyl
import jax
import numpy as np
import pinocchio as pin

from borinot_jax import dynamics as bd
from .crocoddyl_reference import crocoddyl_models as cm


def test_pinocchio_version_matches_crocoddyl_wheel():
    assert pin.__version__ == "4.0.0", f"crocoddyl {crocoddyl.__version__} needs pin 4.0.0, found {pin.__version__}"


def test_crocoddyl_hover_acceleration_is_zero(borinot_desc, borinot):
    """Our hover thrusts give zero acceleration in Crocoddyl too (so gravity is on there)."""
    x0 = np.asarray(bd.zero_state(borinot.nj))
    u_hover = np.asarray(jax.jit(bd.hover_controls)(borinot, x0))
    state, actuation = cm.state_and_actuation(borinot_desc)
    dam = crocoddyl.DifferentialActionModelFreeFwdDynamics(state, actuation, crocoddyl.CostModelSum(state, actuation.nu))
    data = dam.createData()
    dam.calc(data, x0, u_hover)
    np.testing.assert_allclose(data.xout, 0.0, atol=1e-10)
    dam.calc(data, x0, np.zeros(actuation.nu))  # free fall: a = g along world -z
    np.testing.assert_allclose(data.xout[:3], [0.0, 0.0, -9.81], atol=1e-10)


def test_crocoddyl_rk4_state_jacobian_is_inexact_and_ours_is_not(borinot_desc, borinot):
    """A known defect of the reference, pinned (benchmarks/RESULTS.md, the campaign's rk4 rows):
    Crocoddyl 3.2.1's ``IntegratedActionModelRK`` (RK4) Fx differs from central differences of
    its own step on the tangent space by ~1e-5 at a tilted, spinning state, where ours agrees
    to ~1e-9; Fu and the step itself agree. The campaign's rk4 rows compare two Newton models
    because of it. If a Crocoddyl release fixes it, the first assertion fails: then tighten the
    rk4 comparisons."""
    from borinot_jax.dynamics.derivatives import rk4_step_jacobians

    quat = np.array([0.24326073, 0.12922252, 0.0915962, 0.9569409])  # the campaign mission s101 #138's x0
    x = np.concatenate([[-1.498969, -1.537137, 1.737615], quat / np.linalg.norm(quat), [1.141992, -0.641577],
                        [-1.615369, -1.116153, 1.279119], [-0.964768, 0.085066, 0.73169], [0.148071, 0.582856]])
    u = np.asarray(jax.jit(bd.hover_controls)(borinot, x))
    dt = 0.04
    state, actuation = cm.state_and_actuation(borinot_desc)
    dam = crocoddyl.DifferentialActionModelFreeFwdDynamics(state, actuation, crocoddyl.CostModelSum(state, actuation.nu))
    model = crocoddyl.IntegratedActionModelRK(dam, crocoddyl.RKType.four, dt)
    data = model.createData()
    model.calc(data, x, u)
    model.calcDiff(data, x, u)
    x_next, Fx, Fu = (np.asarray(a) for a in jax.jit(rk4_step_jacobians)(borinot, x, u, dt))
    assert np.max(np.abs(state.diff(data.xnext, x_next))) < 1e-12  # the same step

    eps = 1e-6
    fd = np.zeros_like(Fx)
    for j in range(state.ndx):
        e = np.zeros(state.ndx)
        e[j] = eps
        dp, dm = model.createData(), model.createData()
        model.calc(dp, state.integrate(x, e), u)
        model.calc(dm, state.integrate(x, -e), u)
        fd[:, j] = state.diff(dm.xnext, dp.xnext) / (2 * eps)
    croc_error, our_error = np.max(np.abs(data.Fx - fd)), np.max(np.abs(Fx - fd))
    print(f"Crocoddyl Fx - FD {croc_error:.2e}, ours {our_error:.2e}")
    assert croc_error > 1e-6, croc_error  # measured 2.1e-5 (3.4e-6 of max |Fx|)
    assert our_error < 1e-7, our_error  # measured 1.3e-9 (the central differences' own error)
    np.testing.assert_allclose(Fu, data.Fu, atol=1e-10 * np.max(np.abs(data.Fu)))
