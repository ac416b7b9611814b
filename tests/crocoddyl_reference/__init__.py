"""Crocoddyl models of our problems, built independently from the same robot description.

Used by tests (the references our dynamics and solver are checked against) and by the
benchmarks (``benchmarks/_common.py`` puts the repository root on ``sys.path``). Requires
the ``test`` extra (``crocoddyl``, which pins ``pin==4.0.0``). Not part of the wheel:
nothing in ``borinot_jax`` imports it.
"""
