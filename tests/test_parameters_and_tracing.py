"""Robot parameters are traced leaves: gradients reach them, and new values never retrace."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from borinot_jax import dynamics as bd

DT = 0.02
STEPS = 15


def rollout_cost(model, x0, us):
    """A smooth scalar of a short rollout (end-effector height and base attitude)."""

    def body(x, u):
        x1 = bd.step(model, x, u, DT)
        return x1, x1

    _, xs = jax.lax.scan(body, x0, us)
    ee = model.frame_id("flying_arm_2__ee")
    _, p_ee = bd.frame_placement(model, xs[-1][: model.nq], ee)
    return p_ee[2] + jnp.sum(xs[-1][3:6] ** 2) + 0.1 * jnp.sum(xs[-1][model.nq :] ** 2)


@pytest.fixture(scope="module")
def rollout_case(borinot):
    """Inputs, compiled cost, and its gradient w.r.t. the whole model pytree (compiled once)."""
    x0 = bd.zero_state(borinot.nj)
    u_hover = bd.hover_controls(borinot, x0)
    rng = np.random.default_rng(60)
    us = u_hover + jnp.asarray(rng.normal(scale=[0.5] * 6 + [0.3] * 2, size=(STEPS, 8)))
    grads = jax.jit(jax.grad(rollout_cost))(borinot, x0, us)
    return x0, us, jax.jit(rollout_cost), grads


# (description, getter of the scalar leaf, setter)
LEAVES = [
    ("tail link mass", lambda m: m.body_mass[2], lambda m, v: m.replace(body_mass=m.body_mass.at[2].set(v))),
    ("link-2 joint offset (link-1 length)", lambda m: m.joint_translation[2, 1],
     lambda m, v: m.replace(joint_translation=m.joint_translation.at[2, 1].set(v))),
    ("base inertia Ixx", lambda m: m.body_inertia[0, 0, 0], lambda m, v: m.replace(body_inertia=m.body_inertia.at[0, 0, 0].set(v))),
    ("rotor-0 moment ratio", lambda m: m.rotor_moment_ratio[0],
     lambda m, v: m.replace(rotor_moment_ratio=m.rotor_moment_ratio.at[0].set(v))),
    ("rotor-2 x position", lambda m: m.rotor_position[2, 0], lambda m, v: m.replace(rotor_position=m.rotor_position.at[2, 0].set(v))),
]


@pytest.mark.parametrize("name,get,set_", LEAVES, ids=[leaf[0] for leaf in LEAVES])
def test_grad_wrt_robot_parameters_matches_finite_differences(borinot, rollout_case, name, get, set_):
    x0, us, cost, grads = rollout_case
    value = float(get(borinot))
    eps = 1e-6 * max(1.0, abs(value))
    fd = (cost(set_(borinot, value + eps), x0, us) - cost(set_(borinot, value - eps), x0, us)) / (2 * eps)
    g = float(get(grads))
    assert abs(g - fd) <= 1e-6 * max(1.0, abs(fd)), f"{name}: grad {g:.8e} vs FD {fd:.8e}"
    assert abs(g) > 1e-8, f"{name}: gradient unexpectedly zero"


def test_no_retrace_when_only_data_changes(borinot):
    """New states, controls, dt and robot parameters reuse one compiled step + Jacobians."""
    traces = []

    def f(model, x, u, dt):
        traces.append(1)
        return bd.step_jacobians(model, x, u, dt)

    jf = jax.jit(f)
    x0 = bd.zero_state(borinot.nj)
    u0 = bd.hover_controls(borinot, x0)
    jf(borinot, x0, u0, 0.02)
    heavier = borinot.replace(body_mass=borinot.body_mass * 1.1, joint_translation=borinot.joint_translation * 0.9)
    x1 = x0.at[:3].set(jnp.array([1.0, -2.0, 3.0])).at[9:].set(0.3)
    jf(heavier, x1, u0 + 0.5, 0.01)
    jf(borinot, x1, u0, 0.005)
    assert len(traces) == 1
    # A structural change (another robot) must compile anew:
    platform = bd.load_robot("borinot_platform")
    jf(platform, bd.zero_state(0), bd.hover_controls(platform, bd.zero_state(0)), 0.02)
    assert len(traces) == 2


def test_vmap_over_robot_variants(borinot):
    """A batch of robot variants (tail masses) is one vmap over the model pytree."""
    masses = jnp.linspace(0.05, 0.3, 5)
    models = jax.vmap(lambda m: borinot.replace(body_mass=borinot.body_mass.at[2].set(m)))(masses)
    x0 = bd.zero_state(borinot.nj)
    u = bd.hover_controls(borinot, x0)
    acc = jax.jit(jax.vmap(lambda m: bd.acceleration(m, x0, u)))(models)
    for k, m in enumerate(masses):
        np.testing.assert_allclose(acc[k], bd.acceleration(borinot.replace(body_mass=borinot.body_mass.at[2].set(m)), x0, u), atol=1e-12)
    assert acc[0, 2] > 0 > acc[-1, 2]  # lighter tail climbs, heavier sinks at hover thrust


def test_float32_step_and_jacobians_agree_with_float64(borinot):
    x0 = bd.zero_state(borinot.nj).at[3:7].set(jnp.array([0.1, -0.2, 0.05, 1.0]) / jnp.linalg.norm(jnp.array([0.1, -0.2, 0.05, 1.0])))
    x0 = x0.at[9:].set(jnp.array([0.5, -0.3, 0.2, 0.4, -0.6, 0.3, 1.0, -1.0]))
    u = bd.hover_controls(borinot, bd.zero_state(borinot.nj)) + 0.3
    f = jax.jit(lambda m, x, u: bd.step_jacobians(m, x, u, 0.02))
    x64, Fx64, Fu64 = f(borinot, x0, u)
    m32 = borinot.astype(jnp.float32)
    x32, Fx32, Fu32 = f(m32, x0.astype(jnp.float32), u.astype(jnp.float32))
    assert x32.dtype == Fx32.dtype == jnp.float32
    for a32, a64 in ((x32, x64), (Fx32, Fx64), (Fu32, Fu64)):  # ~1e-6 relative is float32 rounding
        np.testing.assert_allclose(a32, a64, atol=2e-5 * float(jnp.abs(a64).max()))
