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
