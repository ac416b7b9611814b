"""Test peers: the other side of each hardware link, as documented (runtime_interfaces.md).

Each fake translates between a real wire protocol and the simulated vehicle's messages
(:mod:`borinot_runtime.transports.sil_protocol` types), so the SIL vehicle
(:mod:`borinot_runtime.sim_vehicle`) can sit behind the real encodings.
"""
