r"""Residuals of a contact's force: ``contact_force`` and ``friction_cone``.

Both read the force f (the contact's rows of :func:`~borinot_jax.dynamics.contact.contact_dynamics`:
point (f_x, f_y, f_z) [N], placement (force [N], moment [N m]), in the contact's axes: its
frame's for ``axes: local``, world-aligned for ``axes: world``) that the constrained dynamics
produces at the node's (x, u). They are bound at compile time to the mission's
:class:`~borinot_jax.dynamics.contact.ContactModel` (static) and name a declared contact
(``contact:`` in a file; its frame here). Which rows hold at a node, and where, is traced
data: a term's reference carries the node's packed
:class:`~borinot_jax.dynamics.contact.ContactState` after its own numbers (the compiler
fills it from the contact schedule, :func:`with_contact_state`), so a new schedule does not
recompile. On a node where the contact does not hold, f = 0.

- ``contact_force`` (3 or 6): f - f_ref (Crocoddyl's ``ResidualModelContactForce``): the
  regularisation of a contact force, or a desired pushing force on a wall;
- ``friction_cone`` (5): A f over the contact's force (f_x, f_y, f_z), with A the 4-facet
  pyramid of Crocoddyl's ``FrictionCone`` (rows ``(±t_i - mu n)^T``, the tangents t_i the
  first two columns of the surface rotation R, then the normal ``n^T`` = R's third column;
  ``mu`` scaled by cos(pi/4) for the inner approximation), always a barrier: the facet rows
  must stay <= 0, the normal row in [min_normal_force_n, max_normal_force_n]
  (Crocoddyl's ``ResidualModelContactFrictionCone`` with its ``ActivationModelQuadraticBarrier``
  on the cone's bounds). ``mu`` and R are traced reference data (a design study can take
  gradients with respect to the friction coefficient).

Jacobians: the rows of df/dx, df/du of
:func:`~borinot_jax.dynamics.contact.contact_force_jacobians` (implicit differentiation of
the KKT conditions), = Crocoddyl's ``df_dx``, ``df_du`` (``tests/test_contact_costs.py``).
A :class:`~borinot_jax.costs.CostStack` computes the forces and their Jacobians once per
node for all its terms of one contact model, with the state of the first such term (the
compiler gives them all the node's state): each extra term costs a few products, not a
solve.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, ClassVar

import numpy as np

from ..._lazy import lazy
from .base import Residual, TermData, TermInput, group, register

jnp = lazy("jax.numpy")
dc = lazy("borinot_jax.dynamics.contact")
linalg = lazy("borinot_jax.linalg")

FACETS = 4  # the friction pyramid's facets (Crocoddyl's usual nf = 4); the dimension is FACETS + 1


@dataclasses.dataclass(frozen=True)
class ContactResidual(Residual):
    """Base of the kinds that read a contact's force. ``contacts``: the problem's
    :class:`~borinot_jax.dynamics.contact.ContactModel` (static), whose contact on ``frame``
    the term prices. Reference: ``own_size`` numbers, then the packed node state."""

    contacts: Any = None

    takes_frame = True
    uses_control = True
    needs_contacts: ClassVar[bool] = True

    def __post_init__(self):
        super().__post_init__()
        if self.contacts is None:
            raise ValueError(f"residual {self.kind!r} needs the problem's contact model (contacts=)")
        if sum(c.frame == self.frame for c in self.contacts.contacts) != 1:
            raise ValueError(f"residual {self.kind!r}: frame {self.frame} must carry exactly one declared contact")

    # -- the priced contact -----------------------------------------------------------------
    @property
    def index(self) -> int:
        return next(i for i, c in enumerate(self.contacts.contacts) if c.frame == self.frame)

    @property
    def rows(self) -> slice:
        return self.contacts.rows(self.contacts.contacts[self.index].name)

    @property
    def contact_dim(self) -> int:
        return self.contacts.contacts[self.index].dim

    # -- references --------------------------------------------------------------------------
    def own_size(self) -> int:
        raise NotImplementedError

    @classmethod
    def for_contact(cls, data: TermData, contact_dim: int, where) -> TermData:
        """A read term's data sized for its contact (3 rows: point, 6: placement); ``where``:
        the term's node, for errors. The mission reader calls it once the contact is known."""
        return data

    def own_neutral(self) -> np.ndarray:
        return np.zeros(self.own_size())

    def ref_size(self, model) -> int:
        return self.own_size() + dc.packed_state_size(self.contacts)

    def neutral_ref(self, model) -> np.ndarray:
        return np.concatenate([self.own_neutral(), dc.pack_state(dc.released_state(self.contacts))])

    def with_contact_state(self, own_ref, state) -> np.ndarray:
        """The full reference of a node: the term's own numbers and the node's ContactState."""
        return np.concatenate([np.asarray(own_ref, float).reshape(self.own_size()), dc.pack_state(state)])

    def _split(self, ref):
        k = self.own_size()
        return ref[:k], dc.unpack_state(self.contacts, ref[k:])

    # -- value and Jacobians -------------------------------------------------------------------
    def _of_force(self, own, f):
        """The residual as a linear map of the contact's force rows: (r, A) with r = A f + c."""
        raise NotImplementedError

    def forces(self, model, x, u, ref):
        """f (nc,): every contact's force at (x, u) under the state in ``ref``."""
        return dc.contact_forces(model, self.contacts, self._split(ref)[1], x, u)

    def force_jacobians(self, model, x, u, ref):
        """(f (nc,), df/dx (nc, ndx), df/du (nc, nu)) under the state in ``ref``."""
        return dc.contact_force_jacobians(model, self.contacts, self._split(ref)[1], x, u)

    def from_forces(self, ref, f):
        """The residual given every contact's force f (nc,) (shared by a stack's terms)."""
        return self._of_force(self._split(ref)[0], f[self.rows])[0]

    def from_force_jacobians(self, ref, f, df_dx, df_du):
        """(r, Rx, Ru) given the forces and their Jacobians (shared by a stack's terms)."""
        r, A = self._of_force(self._split(ref)[0], f[self.rows])
        return r, linalg.small_matmul(A, df_dx[self.rows]), linalg.small_matmul(A, df_du[self.rows])

    def __call__(self, model, x, u, ref):
        return self.from_forces(ref, self.forces(model, x, u, ref))

    def jacobians(self, model, x, u, ref):
        return self.from_force_jacobians(ref, *self.force_jacobians(model, x, u, ref))


@register
@dataclasses.dataclass(frozen=True)
class ContactForce(ContactResidual):
    kind = "contact_force"
    yaml_keys = ("force_n", "moment_nm")
    slot_order = 10
    doc_residual = "a contact's force − ref, its axes (3: point; 6: placement, force then moment)"
    doc_keys = "`contact`, `force_n` (default 0), `moment_nm` (placement; default 0)"
    doc_weights = "a number or a list of 3 (point) / 6 (placement)"

    def dim(self, model) -> int:
        return self.contact_dim

    def own_size(self) -> int:
        return self.contact_dim

    def _of_force(self, own, f):
        return f - own, jnp.eye(self.contact_dim, dtype=f.dtype)

    @classmethod
    def read(cls, term: TermInput) -> TermData:
        force = np.array(term.keys["force_n"].vector(3)) if "force_n" in term.keys else np.zeros(3)
        moment = np.array(term.keys["moment_nm"].vector(3)) if "moment_nm" in term.keys else None
        ref = force if moment is None else np.concatenate([force, moment])
        aw = term.activation_weights
        if aw is None:
            return TermData(ref)
        return TermData(ref, np.array(aw.vector(len(aw.value))) if isinstance(aw.value, list) else group(aw, 1))

    @classmethod
    def for_contact(cls, data: TermData, contact_dim: int, where) -> TermData:
        ref = np.asarray(data.ref, float)
        if contact_dim == 3 and ref.shape[0] == 6:
            raise where.error("'moment_nm' is only for a placement contact (type: placement)")
        if contact_dim == 6 and ref.shape[0] == 3:
            ref = np.concatenate([ref, np.zeros(3)])
        w = data.act_weights
        if w is not None:
            w = np.full(contact_dim, w[0]) if w.shape[0] == 1 else w
            if w.shape[0] != contact_dim:
                raise where.error(f"expected activation_weights of {contact_dim} numbers for this contact, got {w.shape[0]}")
        return TermData(ref, w)


def surface_rotation(normal) -> np.ndarray:
    """R (3, 3) whose third column is the unit ``normal``: the smallest rotation taking z to
    it (Eigen's ``Quaternion::FromTwoVectors``, as Crocoddyl's examples build a cone's R)."""
    n = np.asarray(normal, float)
    n = n / np.linalg.norm(n)
    z = np.array([0.0, 0.0, 1.0])
    c = float(z @ n)
    if c < -1.0 + 1e-12:  # z -> -z: a half turn about x
        return np.diag([1.0, -1.0, -1.0])
    k = np.cross(z, n)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + K + K @ K / (1.0 + c)


def cone_matrix(mu, R):
    """A (FACETS + 1, 3) of Crocoddyl's ``FrictionCone`` for the effective coefficient mu."""
    xp = np if isinstance(R, np.ndarray) else jnp
    rows = []
    for i in range(FACETS // 2):
        t = 2.0 * math.pi / FACETS * i
        tangent = math.cos(t) * R[:, 0] + math.sin(t) * R[:, 1]
        rows += [tangent - mu * R[:, 2], -tangent - mu * R[:, 2]]
    return xp.stack(rows + [R[:, 2]])


@register
@dataclasses.dataclass(frozen=True)
class FrictionCone(ContactResidual):
    kind = "friction_cone"
    allows_barrier = True  # it always is one; ``activation: barrier`` is accepted
    yaml_keys = ("friction_coefficient", "normal", "inner_approximation", "min_normal_force_n", "max_normal_force_n")
    slot_order = 11
    doc_residual = "A f: a 4-facet friction pyramid, then the normal force (5); always a barrier"
    doc_keys = ("`contact`, `friction_coefficient`, `normal` (contact axes; default [0, 0, 1]), "
                "`inner_approximation` (default true), `min_normal_force_n` (default 0), `max_normal_force_n`")
    doc_weights = "a number or a list of 5"

    def dim(self, model) -> int:
        return FACETS + 1

    def own_size(self) -> int:
        return 10  # mu (effective), R (3x3, row-major)

    def own_neutral(self) -> np.ndarray:
        return np.concatenate([[1.0], np.eye(3).ravel()])

    def _of_force(self, own, f):
        A = cone_matrix(own[0], own[1:].reshape(3, 3))
        lin = f[:3]
        A_full = A if self.contact_dim == 3 else jnp.concatenate([A, jnp.zeros((FACETS + 1, 3), f.dtype)], axis=1)
        return A @ lin, A_full

    @classmethod
    def read(cls, term: TermInput) -> TermData:
        keys = term.keys
        if "friction_coefficient" not in keys:
            raise term.node.error("a friction_cone term needs 'friction_coefficient' (mu > 0)")
        mu = keys["friction_coefficient"].number(positive=True)
        normal = np.array(keys["normal"].vector(3)) if "normal" in keys else np.array([0.0, 0.0, 1.0])
        if np.linalg.norm(normal) < 1e-9:
            raise keys["normal"].error("expected a non-zero normal")
        inner = keys["inner_approximation"].boolean() if "inner_approximation" in keys else True
        lo = keys["min_normal_force_n"].number(min=0.0) if "min_normal_force_n" in keys else 0.0
        hi = keys["max_normal_force_n"].number(positive=True) if "max_normal_force_n" in keys else math.inf
        if hi <= lo:
            raise keys["max_normal_force_n"].error(f"expected more than min_normal_force_n = {lo:g}, got {hi:g}")
        mu_eff = mu * math.cos(math.pi / FACETS) if inner else mu
        ref = np.concatenate([[mu_eff], surface_rotation(normal).ravel()])
        lb = np.concatenate([np.full(FACETS, -math.inf), [lo]])
        ub = np.concatenate([np.zeros(FACETS), [hi]])
        aw = term.activation_weights
        return TermData(ref, group(aw, FACETS + 1) if aw is not None else None, lb, ub)
