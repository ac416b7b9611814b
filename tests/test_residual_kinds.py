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


@pytest.mark.parametrize("kind", rs.KINDS)
def test_every_kind_is_complete(kind, borinot):
    cls = rs.REGISTRY[kind]
    assert cls.kind == kind and cls.doc_residual and cls.doc_keys and cls.doc_weights
    res = rs.make_residual(kind, 3 if cls.takes_frame else -1)
    assert hash(res) == hash(rs.make_residual(kind, 3 if cls.takes_frame else -1))  # static, by value
    assert res.neutral_ref(borinot).shape == (res.ref_size(borinot),)
    with pytest.raises(ValueError, match="frame"):
        rs.make_residual(kind, -1 if cls.takes_frame else 3)


@pytest.mark.parametrize("kind", rs.KINDS)
def test_every_kind_reads_a_minimal_term(kind, borinot_desc, borinot):
    robot = RobotInfo.of(borinot_desc)
    cls = rs.REGISTRY[kind]
    term = {"kind": kind, "weight": 2.0} | ({"frame": "flying_arm_2__ee"} if cls.takes_frame else {})
    x0 = np.zeros(robot.nx)
    x0[6] = 1.0
    spec = read_term("t", Node(term, "m.yaml", "defaults.t"), robot, x0)
    assert spec.kind == kind and spec.weight == 2.0
    if spec.ref is not None:  # None: a control term on the hover controls
        assert spec.ref.shape == (rs.make_residual(kind, 0 if cls.takes_frame else -1).ref_size(borinot),)
    with pytest.raises(ConfigError, match="unknown key"):
        read_term("t", Node(term | {"nonsense_key": 1}, "m.yaml", "defaults.t"), robot, x0)


def test_an_unknown_kind_lists_the_registered_ones():
    with pytest.raises(ValueError, match="expected one of state, control"):
        rs.make_residual("flux_capacitor")
