"""The residual registry: every kind is complete, documented, and readable from a file.

(Values and Jacobians of every kind against finite differences: tests/test_missions.py,
which fails if a registered kind has no case there.)
"""

import numpy as np
import pytest

from borinot_jax._validate import ConfigError, Node
from borinot_jax.costs import residuals as rs
from borinot_jax.missions.schema import RobotInfo, read_term

DOCS = __import__("pathlib").Path(__file__).resolve().parent.parent / "docs" / "mission_schema.md"


def test_the_docs_table_is_generated_from_the_registry():
    text = DOCS.read_text()
    begin = text.index("-->", text.index("<!-- residual kinds")) + 4
    end = text.index("<!-- end of residual kinds -->")
    assert text[begin:end].strip() == rs.markdown_table(), "regenerate with: python -m borinot_jax.costs.residuals"


def _contacts(model):
    """A contact model with a contact on frame 3 (the contact kinds price it)."""
    from borinot_jax.dynamics.contact import ContactFrame, ContactModel

    return ContactModel((ContactFrame("c", 3, "point", "world"),))


@pytest.mark.parametrize("kind", rs.KINDS)
def test_every_kind_is_complete(kind, borinot):
    cls = rs.REGISTRY[kind]
    assert cls.kind == kind and cls.doc_residual and cls.doc_keys and cls.doc_weights
    contacts = _contacts(borinot) if cls.needs_contacts else None
    res = rs.make_residual(kind, 3 if cls.takes_frame else -1, contacts)
    assert hash(res) == hash(rs.make_residual(kind, 3 if cls.takes_frame else -1, _contacts(borinot) if contacts else None))
    assert res.neutral_ref(borinot).shape == (res.ref_size(borinot),)
    with pytest.raises(ValueError, match="frame"):
        rs.make_residual(kind, -1 if cls.takes_frame else 3, contacts)


@pytest.mark.parametrize("kind", rs.KINDS)
def test_every_kind_reads_a_minimal_term(kind, borinot_desc, borinot):
    robot = RobotInfo.of(borinot_desc)
    cls = rs.REGISTRY[kind]
    from borinot_jax._choices import ContactAxes, ContactType
    from borinot_jax.costs.residuals.contact import ContactResidual
    from borinot_jax.missions.schema import ContactSpec

    term = {"kind": kind, "weight": 2.0}
    if cls.needs_contacts:
        term |= {"contact": "tip"} | ({"friction_coefficient": 0.5} if kind == "friction_cone" else {})
    elif cls.takes_frame:
        term |= {"frame": "flying_arm_2__ee"}
    declared = (ContactSpec("tip", "flying_arm_2__ee", ContactType.POINT, ContactAxes.WORLD, (0.0, 20.0), None, None),)
    x0 = np.zeros(robot.nx)
    x0[6] = 1.0
    spec = read_term("t", Node(term, "m.yaml", "defaults.t"), robot, x0, declared)
    assert spec.kind == kind and spec.weight == 2.0
    if issubclass(cls, ContactResidual):  # its own numbers; the node's contact state is appended at compile time
        assert spec.frame == "flying_arm_2__ee"
        assert spec.ref.shape == (rs.make_residual(kind, 3, _contacts(borinot)).own_size(),)
    elif spec.ref is not None:  # None: a control term on the hover controls
        assert spec.ref.shape == (rs.make_residual(kind, 0 if cls.takes_frame else -1).ref_size(borinot),)
    with pytest.raises(ConfigError, match="unknown key"):
        read_term("t", Node(term | {"nonsense_key": 1}, "m.yaml", "defaults.t"), robot, x0, declared)


def test_an_unknown_kind_lists_the_registered_ones():
    with pytest.raises(ValueError, match="expected one of state, control"):
        rs.make_residual("flux_capacitor")


def test_centroidal_momentum_is_pinocchios(borinot_desc, borinot):
    """The centroidal_momentum residual against Pinocchio on random states: its value is
    ``computeCentroidalMomentum`` (minus the reference), its velocity Jacobian the centroidal
    map A_G of ``ccrba``."""
    import jax
    import jax.numpy as jnp
    import pinocchio as pin

    from .helpers import random_states

    pm = borinot_desc.pin_model
    pd = pm.createData()
    res = rs.make_residual("centroidal_momentum")
    ref = np.array([0.1, -0.2, 0.3, 0.01, 0.02, -0.03])
    u = jnp.zeros(borinot.nu)
    jac = jax.jit(lambda x: res.jacobians(borinot, x, u, jnp.asarray(ref)))
    for x in random_states(pm, 4, seed=12):
        q, v = x[: pm.nq], x[pm.nq :]
        hg = pin.computeCentroidalMomentum(pm, pd, q, v)
        r, Rx, _ = (np.asarray(a) for a in jac(jnp.asarray(x)))
        np.testing.assert_allclose(r, np.concatenate([hg.linear, hg.angular]) - ref, atol=1e-12)
        Ag = pin.ccrba(pm, pd, q, v)
        np.testing.assert_allclose(Rx[:, pm.nv :], Ag, atol=1e-12)
