# Borinot without a limb: the bare hexacopter. The URDF is our copy of the inertial data of
# hidro-iri/hidro_robots robots/borinot/borinot.urdf (HEAD 6cc6453): base 2.049 kg, COM
# (0, 0, 0.0341) m, inertia diag(0.017598, 0.017957, 0.029599) kg m^2; the six rotor links are
# added below, as for `borinot` (total 2.079 kg, hover 3.399 N per rotor).
# Sources: ../shared/docs/borinot_model.md section 5.
name: borinot_platform
description: Borinot hexacopter platform without limb (6 x 16.1 N rotors, total mass 2.079 kg).
urdf:
  path: urdf/borinot_platform.urdf
base_frame: borinot__base_link
moment_ratio_m: 0.016894178          # as borinot.yaml
thrust_bounds_n: [0.0, 16.1]         # as borinot.yaml
rotor_body:                          # as borinot.yaml
  mass_kg: 0.005
  inertia_kgm2: [9.75e-07, 2.73104e-04, 2.74004e-04]
rotors:                              # as borinot.yaml
  - {name: rotor0, position_m: [0.0, -0.185, 0.05], axis: [0, 0, 1], spin: +1}
  - {name: rotor1, position_m: [0.0, 0.185, 0.05], axis: [0, 0, 1], spin: -1}
  - {name: rotor2, position_m: [0.1602146997, 0.0925, 0.05], axis: [0, 0, 1], spin: +1}
  - {name: rotor3, position_m: [-0.1602146997, -0.0925, 0.05], axis: [0, 0, 1], spin: -1}
  - {name: rotor4, position_m: [0.1602146997, -0.0925, 0.05], axis: [0, 0, 1], spin: -1}
  - {name: rotor5, position_m: [-0.1602146997, 0.0925, 0.05], axis: [0, 0, 1], spin: +1}
power_model:                         # rotors as borinot.yaml (same propulsion; sources there)
  battery_voltage_v: 22.2
  rotor_current:
    - {thrust_n: 4.7, current_a: 5.0}
    - {thrust_n: 16.1, current_a: 35.0}
