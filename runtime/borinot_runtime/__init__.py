"""borinot_runtime: the onboard runtime that flies borinot_jax's MPC on a vehicle.

The same code path flies the software-in-the-loop vehicle (``borinot fly --sim``) and, with
the PX4 and ODRI drivers, the real robot. Pieces, one concept each:

- :mod:`.clock` — the time source (monotonic wall clock, or a fake one for tests and replay);
- :mod:`.interfaces` — the typed messages and the two vehicle-side protocols (flight
  controller, joint driver) every transport implements;
- :mod:`.supervisor` — the safety state machine and its watchdogs (pure logic);
- :mod:`.odometry_gate` — rejects NaN or implausible odometry samples on receipt;
- :mod:`.scheduler` — absolute-deadline fixed-rate scheduling and timing statistics;
- :mod:`.realtime` — best-effort SCHED_FIFO / affinity / mlockall / gc.freeze, with a report;
- :mod:`.log` — MCAP logging from a background thread, and reading logs back;
- :mod:`.transports` — vehicle transports (the SIL vehicle's UDP one here; PX4/ODRI next);
- :mod:`.sim_vehicle` — the simulated vehicle process (MuJoCo in real time at 1 kHz; its
  logic in :mod:`.sim_vehicle_model`).

Frames and units everywhere in this package are borinot_jax's (docs/architecture.md): world
frame z up, base frame x forward z up, base velocities in the base frame, SI units, times in
seconds of the runtime's monotonic clock. Drivers convert at the boundary (PX4 is NED/FRD).
"""
