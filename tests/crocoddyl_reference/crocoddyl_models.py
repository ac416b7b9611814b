"""Crocoddyl models built from a :class:`RobotDescription`, independently of our JAX code.

Only the description (Pinocchio model with rotor bodies merged, rotor list, bounds) is shared:
dynamics, actuation, integration and costs are Crocoddyl's own.
"""

from __future__ import annotations

import crocoddyl
import numpy as np
import pinocchio as pin

from borinot_jax.dynamics.description import RobotDescription


def state_and_actuation(desc: RobotDescription):
    """Crocoddyl ``StateMultibody`` and ``ActuationModelFloatingBaseThrusters`` of a robot."""
    state = crocoddyl.StateMultibody(desc.pin_model)
    thrusters = []
    for r in desc.rotors:
        z = r.axis / np.linalg.norm(r.axis)
        # any rotation whose third column is the thrust axis
        helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        x = np.cross(helper, z)
        x /= np.linalg.norm(x)
        R = np.column_stack([x, np.cross(z, x), z])
        kind = crocoddyl.ThrusterType.CW if r.spin > 0 else crocoddyl.ThrusterType.CCW
        thrusters.append(crocoddyl.Thruster(pin.SE3(R, r.position), r.moment_ratio, kind, r.thrust_min, r.thrust_max))
    actuation = crocoddyl.ActuationModelFloatingBaseThrusters(state, thrusters)
    return state, actuation


def control_bounds(desc: RobotDescription) -> tuple[np.ndarray, np.ndarray]:
    lb = np.concatenate([[r.thrust_min for r in desc.rotors], desc.torque_bounds[:, 0]])
    ub = np.concatenate([[r.thrust_max for r in desc.rotors], desc.torque_bounds[:, 1]])
    return lb, ub


def integrated_model(desc: RobotDescription, dt: float, integrator: str = "euler", costs=None, state=None, actuation=None):
    """A Crocoddyl integrated action model (free forward dynamics) with optional costs."""
    if state is None or actuation is None:
        state, actuation = state_and_actuation(desc)
    if costs is None:
        costs = crocoddyl.CostModelSum(state, actuation.nu)
    dam = crocoddyl.DifferentialActionModelFreeFwdDynamics(state, actuation, costs)
    if integrator == "euler":
        iam = crocoddyl.IntegratedActionModelEuler(dam, dt)
    elif integrator == "rk4":
        iam = crocoddyl.IntegratedActionModelRK(dam, crocoddyl.RKType.four, dt)
    else:
        raise ValueError(integrator)
    lb, ub = control_bounds(desc)
    iam.u_lb, iam.u_ub = lb, ub
    return iam


def activation(weights, lb, ub, residual_dim: int):
    """The Crocoddyl activation equal to our 1/2 sum w (r - clip(r, lb, ub))^2 (weight 1)."""
    weights, lb, ub = (np.asarray(a, float) for a in (weights, lb, ub))
    if np.all(lb == 0) and np.all(ub == 0):
        if np.all(weights == 1):
            return crocoddyl.ActivationModelQuad(residual_dim)
        return crocoddyl.ActivationModelWeightedQuad(weights)
    bounds = crocoddyl.ActivationBounds(lb, ub)
    if np.all(weights == 1):
        return crocoddyl.ActivationModelQuadraticBarrier(bounds)
    return crocoddyl.ActivationModelWeightedQuadraticBarrier(bounds, weights)


def shooting_problem(desc: RobotDescription, x0, dt, running_costs, terminal_costs, integrator: str = "euler"):
    """A Crocoddyl ShootingProblem.

    Args:
      running_costs: per node, a list of (name, residual, activation, weight) tuples built
        with Crocoddyl's own residual/activation classes (see ``tests/test_solver_crocoddyl``).
      terminal_costs: the same for the terminal node (cost not scaled by dt).
    """
    state, actuation = state_and_actuation(desc)
    models = []
    for k, terms in enumerate(running_costs):
        costs = crocoddyl.CostModelSum(state, actuation.nu)
        for name, residual, act, weight in terms:
            costs.addCost(name, crocoddyl.CostModelResidual(state, act, residual), weight)
        models.append(integrated_model(desc, float(dt[k]), integrator, costs, state, actuation))
    costs = crocoddyl.CostModelSum(state, actuation.nu)
    for name, residual, act, weight in terminal_costs:
        costs.addCost(name, crocoddyl.CostModelResidual(state, act, residual), weight)
    terminal = integrated_model(desc, 0.0, integrator, costs, state, actuation)
    return crocoddyl.ShootingProblem(np.asarray(x0, float), models, terminal), state, actuation
