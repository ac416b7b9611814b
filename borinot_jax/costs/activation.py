r"""The one activation of every residual component: a weighted quadratic outside a box.

.. math::  a(r) = \tfrac12 \sum_i w_i\, (r_i - \mathrm{clip}(r_i, lb_i, ub_i))^2

``lb = ub = 0`` gives a (weighted) quadratic, ``lb < ub`` a (weighted) quadratic barrier that
is zero inside [lb, ub] (Crocoddyl's ``ActivationModel(Weighted)Quad(ratic)Barrier``). Zero
weights switch components off, so every cost term of a problem is one slot of data.
"""

from __future__ import annotations

import jax.numpy as jnp


def activation(r, weights, lb, ub):
    """(value, gradient (nr,), Hessian diagonal (nr,)) of the activation at residual r (nr,)."""
    d = r - jnp.clip(r, lb, ub)
    value = 0.5 * jnp.sum(weights * d * d)
    # Closed test (<=, >=): with lb = ub the activation is a plain quadratic everywhere.
    outside = (r <= lb) | (r >= ub)
    return value, weights * d, weights * outside.astype(r.dtype)
