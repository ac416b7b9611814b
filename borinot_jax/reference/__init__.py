"""Independent reference implementations used by tests and benchmarks.

Requires the ``test`` extra (``crocoddyl``, which pins ``pin==4.0.0``). Nothing in the
library imports this package.
"""
