"""Rigid-body algorithms against Pinocchio on random states (float64, many samples).

Robots: Borinot (2-DoF limb), the bare platform (no joints), and a random 8-joint tree with
branching and all supported joint types (RX, RY, RZ, revolute-unaligned, PX, PY, PZ,
prismatic-unaligned; random placements and inertias from Pinocchio), and the random-tree
robots of the campaign (benchmarks/campaign.py ``random_tree_robot``: written as a URDF and a
platform file, read back through ``load_description`` as a user's robot would be).
"""

import jax
import jax.numpy as jnp
import numpy as np
import pinocchio as pin
import pytest

from borinot_jax import dynamics as bd

from .helpers import random_states

TOL = 1e-10  # relative to max(1, |reference|)
N_SAMPLES = 25


def assert_rel(actual, desired, tol=TOL, what=""):
    desired = np.asarray(desired)
    err = np.abs(np.asarray(actual) - desired).max() / max(1.0, np.abs(desired).max())
    assert err <= tol, f"{what}: relative error {err:.2e} > {tol:.0e}"


def full_mass_matrix(pm, pd, q):
    M = pin.crba(pm, pd, q)
    return np.triu(M) + np.triu(M, 1).T


def checked_frames(model):
    """All frames of the URDF robots; on the random tree, its offset 'tip' frames."""
    names = [n for n in model.frame_names if n.startswith("tip")] or list(model.frame_names)
    return [model.frame_id(n) for n in names]


def evaluate(model, X, A):
    """All algorithms for a batch of states, one compiled function."""
    nq = model.nq
    fids = checked_frames(model)

    def one(x, a):
        q, v = x[:nq], x[nq:]
        frames = [bd.frame_placement(model, q, f) for f in fids]
        vloc = [bd.frame_velocity_local(model, q, v, f) for f in fids]
        vwa = [bd.frame_velocity_world_aligned(model, q, v, f) for f in fids]
        tau, dq, dv, M2 = bd.rnea_with_derivatives(model, q, v, a)
        return dict(
            rnea=bd.rnea(model, q, v, a), crba=bd.crba(model, q), nle=bd.nonlinear_effects(model, q, v),
            aba=bd.aba(model, q, v, a), fd_crba=bd.forward_dynamics(model, q, v, a, "crba"),
            com=bd.center_of_mass(model, q), hg=jnp.concatenate(bd.centroidal_momentum(model, q, v)),
            frame_R=jnp.stack([f[0] for f in frames]), frame_p=jnp.stack([f[1] for f in frames]),
            v_local=jnp.stack([jnp.concatenate(f) for f in vloc]), v_wa=jnp.stack([jnp.concatenate(f) for f in vwa]),
            tau=tau, dtau_dq=dq, dtau_dv=dv, M2=M2,
        )

    return jax.jit(jax.vmap(one))(X, A)


def campaign_tree(seed: int, j: int, folder):
    """Random-tree robot j of campaign seed, through its files."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    import campaign

    tree = campaign.random_tree_robot(seed, j)
    campaign.write_files(campaign.tree_files(tree), folder)
    return bd.load_description(folder / "robots" / f"{tree['name']}.yaml")


@pytest.mark.parametrize("robot", ["borinot", "borinot_platform", "tree",
                                   "campaign_tree_s104_0", "campaign_tree_s104_2"])
def test_algorithms_match_pinocchio(robot, request, tmp_path):
    if robot.startswith("campaign_tree"):
        seed, j = map(int, robot.removeprefix("campaign_tree_s").split("_"))
        desc = campaign_tree(seed, j, tmp_path)
    else:
        desc = request.getfixturevalue("tree_desc") if robot == "tree" else bd.load_description(robot)
    model = bd.build_model(desc)
    pm = desc.pin_model
    pd = pm.createData()
    X = random_states(pm, N_SAMPLES, seed=20, vel_scale=2.0)
    A = np.random.default_rng(21).normal(size=(N_SAMPLES, pm.nv))
    out = evaluate(model, X, A)
    names = [model.frame_names[f] for f in checked_frames(model)]
    frame_ids = [pm.getFrameId(name) for name in names]
    for k in range(N_SAMPLES):
        q, v, a = X[k, : pm.nq], X[k, pm.nq :], A[k]
        assert_rel(out["rnea"][k], pin.rnea(pm, pd, q, v, a), what="rnea")
        assert_rel(out["crba"][k], full_mass_matrix(pm, pd, q), what="crba")
        assert_rel(out["nle"][k], pin.nonLinearEffects(pm, pd, q, v), what="nle")
        assert_rel(out["aba"][k], pin.aba(pm, pd, q, v, a), what="aba")
        assert_rel(out["fd_crba"][k], pin.aba(pm, pd, q, v, a), what="forward dynamics (crba)")
        assert_rel(out["com"][k], pin.centerOfMass(pm, pd, q), what="com")
        hg = pin.computeCentroidalMomentum(pm, pd, q, v)
        assert_rel(out["hg"][k], np.concatenate([hg.linear, hg.angular]), what="centroidal momentum")
        pin.forwardKinematics(pm, pd, q, v)
        pin.updateFramePlacements(pm, pd)
        for i, fid in enumerate(frame_ids):
            assert_rel(out["frame_R"][k, i], pd.oMf[fid].rotation, what=f"frame {names[i]} rotation")
            assert_rel(out["frame_p"][k, i], pd.oMf[fid].translation, what=f"frame {names[i]} position")
            assert_rel(out["v_local"][k, i], pin.getFrameVelocity(pm, pd, fid, pin.LOCAL).vector, what="LOCAL velocity")
            assert_rel(out["v_wa"][k, i], pin.getFrameVelocity(pm, pd, fid, pin.LOCAL_WORLD_ALIGNED).vector, what="LWA velocity")
        pin.computeRNEADerivatives(pm, pd, q, v, a)
        assert_rel(out["tau"][k], pin.rnea(pm, pm.createData(), q, v, a), what="world-frame rnea")
        assert_rel(out["dtau_dq"][k], pd.dtau_dq, what="dtau/dq")
        assert_rel(out["dtau_dv"][k], pd.dtau_dv, what="dtau/dv")
        assert_rel(out["M2"][k], full_mass_matrix(pm, pd, q), what="M (world composites)")
