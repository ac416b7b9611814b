"""Whole-body dynamics of a free-flying multibody with rotors, in JAX.

Data flow: platform file + URDF --:func:`load_description`--> :class:`RobotDescription`
(numpy) --:func:`build_model`--> :class:`RobotModel` (traced pytree) --> pure functions
``f(model, x, u, ...)`` below. See :mod:`borinot_jax.dynamics.state` for the state layout.
"""

from .actuation import actuation_matrix, allocation_matrix, generalized_force, hover_controls
from .derivatives import JacobianMethod, acceleration_derivatives, step_jacobians
from .description import (
    PowerModel,
    RobotDescription,
    RotorDescription,
    bundled_platforms,
    description_from_pinocchio,
    load_description,
    load_platform_file,
)
from .integrators import INTEGRATORS, Integrator, acceleration, euler_step, forward_dynamics, rk4_step, state_derivative, step
from .kinematics import frame_placement, frame_velocity_local, frame_velocity_world_aligned
from .model import RobotModel, build_model, load_model_file, load_robot, save_model
from .rigid_body import aba, center_of_mass, centroidal_momentum, crba, forward_kinematics, nonlinear_effects, rnea
from .rnea_derivatives import rnea_with_derivatives
from .state import difference, integrate, jdifference, jintegrate
from .state import zero as zero_state

__all__ = [
    "INTEGRATORS",
    "Integrator",
    "JacobianMethod",
    "PowerModel",
    "RobotDescription",
    "RobotModel",
    "RotorDescription",
    "aba",
    "acceleration",
    "acceleration_derivatives",
    "actuation_matrix",
    "allocation_matrix",
    "build_model",
    "bundled_platforms",
    "center_of_mass",
    "centroidal_momentum",
    "crba",
    "description_from_pinocchio",
    "difference",
    "euler_step",
    "forward_dynamics",
    "forward_kinematics",
    "frame_placement",
    "frame_velocity_local",
    "frame_velocity_world_aligned",
    "generalized_force",
    "hover_controls",
    "integrate",
    "jdifference",
    "jintegrate",
    "load_description",
    "load_model_file",
    "load_platform_file",
    "load_robot",
    "nonlinear_effects",
    "rk4_step",
    "rnea",
    "rnea_with_derivatives",
    "save_model",
    "state_derivative",
    "step",
    "step_jacobians",
    "zero_state",
]
