"""Metrics of a solved mission, as differentiable JAX functions of the optimum (xs*, us*).

Each metric is a scalar of the solution (and of the design, through the robot model), so its
gradient with respect to the design goes through the solver by the implicit adjoint (the
solution's xs/us cotangents), not only through the envelope theorem as J* alone would.

Peaks are smooth: ``softmax_peak(x, scale) = scale * log(mean(exp(x / scale)))
+ max(x)`` computed stably, i.e. a log-mean-exp with a temperature ``scale`` in the metric's
own unit. It lies within [max - scale log(n), max] of the true maximum over n nodes and is
differentiable everywhere (the true maximum's gradient jumps between nodes). The default
temperatures (:data:`PEAK_SCALES`) are small against the quantities (0.02 N m, 0.2 deg, 5 W):
the smooth peak is within ``scale * log(n)`` of the maximum (≈ 0.1 N m, 1 deg, 28 W at
n = 250) and usually far closer when one node dominates. The exact peaks are reported too.

Padding nodes (dt = 0) count in no metric.

Metrics (units):
  cost: the optimal cost J* (-).
  energy_j: electrical energy of rotors and limb over the mission [J] (the platform's power
    model, ``borinot_jax.analysis``; limb: positive mechanical power + winding losses; the
    positive part is smoothed like the peaks).
  peak_power_w: smooth peak of the electrical power [W].
  peak_torque_nm: smooth peak of |tau| over all joints [N m] (``peak_torque_<joint>_nm`` per joint).
  peak_tilt_deg: smooth peak of the base's tilt, the angle between its z axis and the vertical [deg].
  converged: 1 when the solver converged, else 0 (not differentiable; constraints on it are
    checked, never optimised).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

PEAK_SCALES = {"torque": 0.02, "tilt": 0.2, "power": 5.0}
# The metrics' names (validated without JAX): schema.BASE_METRICS, schema.metric_names.


def softmax_peak(x, scale, mask=None):
    """Smooth maximum of x (n,) over the entries where ``mask`` is true (see the module docstring)."""
    if mask is None:
        mask = jnp.ones(x.shape, bool)
    top = jax.lax.stop_gradient(jnp.max(jnp.where(mask, x, -jnp.inf)))
    z = jnp.where(mask, (x - top) / scale, -jnp.inf)
    return top + scale * (jax.scipy.special.logsumexp(z) - jnp.log(jnp.sum(mask)))


def _softplus(x, scale):
    return scale * jnp.logaddexp(0.0, x / scale)


def tilt_deg(quat_xyzw):
    """Angle between the base z axis and the world vertical [deg], quaternions (..., 4) xyzw."""
    x, y = quat_xyzw[..., 0], quat_xyzw[..., 1]
    cos_tilt = 1.0 - 2.0 * (x * x + y * y)  # R_zz
    return jnp.degrees(jnp.arccos(jnp.clip(cos_tilt, -1.0 + 1e-12, 1.0 - 1e-12)))


def mission_metrics(problem, sol, power) -> dict:
    """Metrics (see the module docstring) of a solution ``sol`` of ``problem`` (padded allowed).

    Args:
      power: the platform's :class:`~borinot_jax.dynamics.description.PowerModel` (plain
        numbers), or None: then energy and power are NaN.
    """
    model = problem.params
    nq, nr = model.nq, model.nr
    xs, us, dt = sol.xs, sol.us, problem.dt
    timed = dt > 0
    thrust, torque = us[:, :nr], us[:, nr:]
    out = {"cost": sol.cost, "converged": (sol.status == 0).astype(xs.dtype)}
    nan = jnp.asarray(jnp.nan, xs.dtype)
    if power is not None:
        rotor_i = power.current_gain * jnp.maximum(thrust, 1e-9) ** power.current_exponent
        p_rotor = power.battery_voltage_v * jnp.sum(rotor_i, axis=1)
        if power.has_joint_actuator and model.nj:
            qd = xs[:-1, nq + 6:]
            current = torque / (power.motor_constant_nm_per_a * power.gear_ratio)
            mech = _softplus(torque * qd, 0.01)
            p_limb = jnp.sum(mech + power.winding_resistance_ohm * current**2, axis=1)
        else:
            p_limb = jnp.zeros_like(p_rotor)
        p = p_rotor + p_limb
        out["energy_j"] = jnp.sum(p * dt)
        out["peak_power_w"] = softmax_peak(p, PEAK_SCALES["power"], timed)
    else:
        out["energy_j"] = out["peak_power_w"] = nan
    if model.nj:
        a = jnp.abs(torque)
        out["peak_torque_nm"] = softmax_peak(jnp.max(a, axis=1), PEAK_SCALES["torque"], timed)
        for j, name in enumerate(model.joint_names):
            out[f"peak_torque_{name}_nm"] = softmax_peak(a[:, j], PEAK_SCALES["torque"], timed)
    else:
        out["peak_torque_nm"] = jnp.zeros((), xs.dtype)
    node_timed = jnp.concatenate([jnp.ones(1, bool), timed])  # state k+1 exists when node k has time
    out["peak_tilt_deg"] = softmax_peak(tilt_deg(xs[:, 3:7]), PEAK_SCALES["tilt"], node_timed)
    return out


def exact_peaks(problem, sol) -> dict:
    """The true (non-smooth) peaks, for reports: |tau| [N m] and tilt [deg]."""
    model = problem.params
    timed = problem.dt > 0
    torque = sol.us[:, model.nr:]
    node_timed = jnp.concatenate([jnp.ones(1, bool), timed])
    out = {"peak_tilt_deg_exact": jnp.max(jnp.where(node_timed, tilt_deg(sol.xs[:, 3:7]), -jnp.inf))}
    if model.nj:
        out["peak_torque_nm_exact"] = jnp.max(jnp.where(timed[:, None], jnp.abs(torque), -jnp.inf))
    return out
