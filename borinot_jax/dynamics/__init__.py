"""Whole-body dynamics of a free-flying multibody with rotors, in JAX.

Data flow: platform file + URDF --:func:`load_description`--> :class:`RobotDescription`
(numpy) --:func:`build_model`--> :class:`RobotModel` (traced pytree) --> pure functions
``f(model, x, u, ...)`` below. See :mod:`borinot_jax.dynamics.state` for the state layout.
"""

from .._lazy import lazy_exports

# Public names and the submodule that owns each, imported on first use (so that reading a
# platform file needs no JAX): ``from borinot_jax.dynamics import load_description``.
_EXPORTS = {
    "ContactFrame": "contact",
    "ContactModel": "contact",
    "ContactState": "contact",
    "INTEGRATORS": "integrators",
    "Integrator": "integrators",
    "JacobianMethod": "derivatives",
    "PowerModel": "description",
    "RobotDescription": "description",
    "RobotModel": "model",
    "RotorDescription": "description",
    "aba": "rigid_body",
    "acceleration": "integrators",
    "acceleration_derivatives": "derivatives",
    "actuation_matrix": "actuation",
    "bounded_hover_allocation": "allocation",
    "hover_allocation": "allocation",
    "minimum_norm_within_bounds": "allocation",
    "allocation_matrix": "actuation",
    "build_model": "model",
    "bundled_platforms": "description",
    "center_of_mass": "rigid_body",
    "centroidal_momentum": "rigid_body",
    "contact_dynamics": "contact",
    "contact_state": "contact",
    "contact_step": "contact",
    "crba": "rigid_body",
    "description_from_pinocchio": "description",
    "difference": "state",
    "euler_step": "integrators",
    "forward_dynamics": "integrators",
    "forward_kinematics": "rigid_body",
    "frame_placement": "kinematics",
    "frame_velocity_local": "kinematics",
    "frame_velocity_world_aligned": "kinematics",
    "generalized_force": "actuation",
    "hover_controls": "actuation",
    "impulse_step": "contact",
    "integrate": "state",
    "jdifference": "state",
    "jintegrate": "state",
    "load_description": "description",
    "load_model_file": "model",
    "load_platform_file": "description",
    "load_robot": "model",
    "nonlinear_effects": "rigid_body",
    "rk4_step": "integrators",
    "rnea": "rigid_body",
    "rnea_with_derivatives": "rnea_derivatives",
    "save_model": "model",
    "state_derivative": "integrators",
    "step": "integrators",
    "step_jacobians": "derivatives",
    "zero_state": "state:zero",
}
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
__all__ = sorted(_EXPORTS)
