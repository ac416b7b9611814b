"""Hover controls within the actuator bounds (borinot_jax/dynamics/allocation.py).

Two independent checks of the QP (minimise |u|^2 subject to B u = B u*, lo <= u <= hi):
an optimality certificate (the KKT conditions: u = B^T lambda + mu_lo - mu_hi with mu >= 0
only on the active bounds, fitted by SciPy's bounded least squares: a zero residual proves u
optimal for this convex QP) and a second solver in the controls themselves (SciPy's
trust-constr, an interior method: its point is feasible, so ours must not be longer).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import Bounds, LinearConstraint, lsq_linear, minimize

from borinot_jax import dynamics as bd
from borinot_jax.dynamics.allocation import bounded_hover_allocation, minimum_norm_within_bounds, outside_bounds
from borinot_jax.missions import compile_mission, load_mission

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import campaign  # noqa: E402


def reference_qp(B, u_star, lo, hi):
    """min |u|^2 s.t. B u = B u*, lo <= u <= hi, in u (trust-constr), or None if it fails."""
    c = B @ u_star
    res = minimize(lambda u: 0.5 * u @ u, np.clip(u_star, lo, hi), jac=lambda u: u, hess=lambda u: np.eye(len(u)),
                   method="trust-constr", constraints=[LinearConstraint(B, c, c)], bounds=Bounds(lo, hi),
                   options={"gtol": 1e-12, "xtol": 1e-14, "maxiter": 5000})
    return res.x if res.status in (1, 2) and np.abs(B @ res.x - c).max() < 1e-7 else None


def kkt_residual(B, u, lo, hi, tol=1e-9):
    """min over lambda, mu >= 0 of |u - B^T lambda - mu_lo + mu_hi| / |u| (mu on active bounds only)."""
    at_lo = np.flatnonzero(u <= lo + tol * np.maximum(1, abs(lo)))
    at_hi = np.flatnonzero(u >= hi - tol * np.maximum(1, abs(hi)))
    E = np.eye(len(u))
    M = np.concatenate([B.T, E[:, at_lo], -E[:, at_hi]], axis=1)
    lb = np.r_[np.full(B.shape[0], -np.inf), np.zeros(len(at_lo) + len(at_hi))]
    fit = lsq_linear(M, u, bounds=(lb, np.full(M.shape[1], np.inf)), tol=1e-14, lsmr_tol="auto")
    return np.linalg.norm(M @ fit.x - u) / np.linalg.norm(u)


def tilted_starts(desc, n, seed):
    """States as the campaign draws them: tilts to 30 deg, spins to 1.5 rad/s, joints in +-1.67 rad."""
    rng = np.random.default_rng(seed)
    nq, nv = desc.pin_model.nq, desc.pin_model.nv
    out = []
    for _ in range(n):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        angle = rng.uniform(0, np.pi / 6)
        q = np.zeros(nq)
        q[3:7] = np.r_[np.sin(angle / 2) * axis, np.cos(angle / 2)]
        q[7:] = rng.uniform(-1.67, 1.67, nq - 7)
        v = np.r_[rng.uniform(-2, 2, 3), rng.uniform(-1.5, 1.5, 3), rng.uniform(-1, 1, nv - 6)]
        out.append(np.r_[q, v])
    return out


def test_inside_the_bounds_it_is_the_minimum_norm_allocation():
    desc = bd.load_description("borinot")
    x = np.r_[np.zeros(6), 1.0, np.zeros(2 + 8)]
    u_star = desc.hover_controls(x)
    lo, hi = desc.control_bounds()
    assert not outside_bounds(u_star, lo, hi).any()
    np.testing.assert_array_equal(minimum_norm_within_bounds(desc.actuation_matrix(), u_star, lo, hi), u_star)


@pytest.mark.parametrize("robot", ["borinot", "borinot_platform"])
def test_outside_the_bounds_it_is_the_minimum_norm_within_them(robot):
    """Where pinv(B) b leaves the thrust bounds (here with an idle thrust of 2.5 N a rotor, as
    ESCs have: the campaign's starts leave [0, 16.1] N once in 1010): the same generalized force,
    within the bounds, at the minimum norm; None only where the second solver finds no point."""
    desc = bd.load_description(robot)
    B, (lo, hi) = desc.actuation_matrix(), desc.control_bounds()
    lo = lo.copy()
    lo[: len(desc.rotors)] = 2.5
    checked = refused = 0
    for x in tilted_starts(desc, 200, seed=5):
        u_star = desc.hover_controls(x)
        if not outside_bounds(u_star, lo, hi).any():
            continue
        u = bounded_hover_allocation(B, _b(desc, x), lo, hi)
        ref = reference_qp(B, u_star, lo, hi)
        if u is None:
            refused += 1
            assert ref is None or outside_bounds(ref, lo, hi).any(), "refused a start the reference QP allocates"
            continue
        checked += 1
        assert not outside_bounds(u, lo, hi).any()
        np.testing.assert_allclose(B @ u, B @ u_star, rtol=0, atol=1e-9 * max(1.0, np.abs(B @ u_star).max()))
        assert kkt_residual(B, u, lo, hi) < 1e-8, "not the minimum norm: the KKT conditions fail"
        assert ref is not None, "the reference QP failed where ours found an allocation"
        assert np.linalg.norm(u) <= np.linalg.norm(ref) * (1 + 1e-9), (np.linalg.norm(u), np.linalg.norm(ref))
    assert checked >= 10, f"only {checked} starts outside the bounds were allocated ({refused} refused)"


def _b(desc, x):
    import pinocchio as pin

    m = desc.pin_model
    return pin.nonLinearEffects(m, m.createData(), x[: m.nq], x[m.nq :])


def test_infeasible_bounds_give_none():
    desc = bd.load_description("borinot_platform")
    B, (lo, hi) = desc.actuation_matrix(), desc.control_bounds()
    x = np.r_[np.zeros(6), 1.0, np.zeros(6)]
    assert bounded_hover_allocation(B, _b(desc, x), lo, np.minimum(hi, 1.0)) is None  # 6 N cannot lift 20 N


def test_a_campaign_start_the_minimum_norm_hover_refused_now_compiles(tmp_path):
    """campaign_s100_00046 (joints far out, spinning: pinv(B) b asks rotor1 for -0.099 N) was
    refused by the validator; it now validates and compiles with bounded hover controls."""
    structures = campaign.parse_structures("euler:100,euler:200,euler:300")
    path = campaign.write_mission(campaign.generate(100, 46, structures), tmp_path)
    spec = load_mission(path)
    mission = compile_mission(spec, bucket=campaign.BUCKET)
    desc = spec.robot.description
    B, (lo, hi) = desc.actuation_matrix(), desc.control_bounds()
    u_star = desc.hover_controls(spec.x0)
    assert outside_bounds(u_star, lo, hi).any()
    u = np.asarray(mission.u_hover)
    assert not outside_bounds(u, lo, hi).any()
    np.testing.assert_allclose(B @ u, B @ u_star, atol=1e-9)
    np.testing.assert_allclose(np.asarray(mission.us_init)[0], u)  # the warm start
    assert kkt_residual(B, u, lo, hi) < 1e-8
    assert np.linalg.norm(u) <= np.linalg.norm(reference_qp(B, u_star, lo, hi)) * (1 + 1e-9)
