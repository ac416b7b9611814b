# Borinot reference build: hexacopter + planar 2-DoF ODRI limb ("flying_arm_2", tail mass at
# the end of link 2). The URDF (links, joints, inertias) is example-robot-data's
# borinot_description/urdf/borinot_flying_arm_2.urdf, which has no rotor links; everything
# about the rotors comes from this file. Sources: ../shared/docs/borinot_model.md.
name: borinot
description: >-
  Borinot hexacopter (6 x 16.1 N) with the 2-DoF flying_arm_2 limb; example-robot-data URDF
  plus the six 5 g rotor bodies of the hidro_robots URDF (total mass 2.940538 kg).
urdf:                                  # found in the installed data files; no loader module
  package: example-robot-data          # (example-robot-data 4.4.0, 5.0.0 and 6.0.0 ship it unchanged)
  file: robots/borinot_description/urdf/borinot_flying_arm_2.urdf
base_frame: borinot__base_link         # FLU: x forward, y left, z up
# c = cm / cf [m]. hidro-iri/hidro_robots robots/common/xacro/multicopter.xacro
# "momentConstant" 0.016894178436859097 ("this is for borinot"); equals the eagle-mpc
# hexacopter370 platform (same F90 1300KV + GemFan 7042 propulsion): 6.991478e-8 / 4.138395e-6.
moment_ratio_m: 0.016894178
# Per-rotor thrust [N]: 16.1 N maximum is the Borinot paper's figure (T-Motor F90 1300KV, 6S).
thrust_bounds_n: [0.0, 16.1]
# Limb torque saturation used in the paper's experiments (ODRI max 0.025 N m/A x 9 x 12 A = 2.7);
# equals the URDF effort limit of both joints.
joint_torque_bounds_nm:
  default: 2.5
# hidro-iri/hidro_robots robots/borinot_flying_arm_2/borinot_flying_arm_2.urdf: links
# borinot__rotor0..5, 0.005 kg each, inertia diag(9.75e-07, 0.000273104, 0.000274004) at the
# rotor origin (rpy 0), fixed to the base. Adding them back gives 2.910538 + 0.030 = 2.940538 kg.
rotor_body:
  mass_kg: 0.005
  inertia_kgm2: [9.75e-07, 2.73104e-04, 2.74004e-04]
# Rotor positions: hidro_robots URDF joints borinot__j_rotor0..5 (radius 0.185 m, z 0.05 m,
# at -90, 90, 30, 210, -30, 150 deg); order = PX4 "Hexarotor X" motors 1..6 (SYS_AUTOSTART 6001).
# Spin: definition.urdf.xacro cw, ccw, cw, ccw, ccw, cw (PX4 Hexa-X: motors 1, 3, 6 CW), i.e.
# s = [+1, -1, +1, -1, -1, +1] in this file's convention (+1 = CW seen from above = +z moment).
rotors:
  - {name: rotor0, position_m: [0.0, -0.185, 0.05], axis: [0, 0, 1], spin: +1}           # PX4 motor 1, right
  - {name: rotor1, position_m: [0.0, 0.185, 0.05], axis: [0, 0, 1], spin: -1}            # PX4 motor 2, left
  - {name: rotor2, position_m: [0.1602146997, 0.0925, 0.05], axis: [0, 0, 1], spin: +1}  # PX4 motor 3, front-left
  - {name: rotor3, position_m: [-0.1602146997, -0.0925, 0.05], axis: [0, 0, 1], spin: -1} # PX4 motor 4, rear-right
  - {name: rotor4, position_m: [0.1602146997, -0.0925, 0.05], axis: [0, 0, 1], spin: -1} # PX4 motor 5, front-right
  - {name: rotor5, position_m: [-0.1602146997, 0.0925, 0.05], axis: [0, 0, 1], spin: +1} # PX4 motor 6, rear-left
# Electrical power model (borinot_jax.analysis; `borinot solve` reports energy / peak power and
# writes power_energy.png from it).
# Rotors: per-motor current I(T) = k T^p through the Borinot paper's two figures, 5 A per motor
# at hover (~4.7 N) and 35 A at full thrust (16.1 N) (../shared/docs/paper_experiments.md):
# p = ln 7 / ln(16.1 / 4.7) ~= 1.58, close to momentum theory's 1.5. Power = battery voltage x
# total current; 22.2 V is the 6S nominal voltage.
# Limb: ODRI actuator, current i = tau / (Kt N) with Kt = 0.025 N m/A, N = 9
# (runtime_interfaces.md section 2.5); power max(tau qdot, 0) + R i^2 (no regeneration plus
# winding losses). R = 0.3 ohm is an *assumption* (typical of a 4004-size 300 KV motor), not a
# Borinot figure.
power_model:
  battery_voltage_v: 22.2
  rotor_current:
    - {thrust_n: 4.7, current_a: 5.0}     # hover, paper
    - {thrust_n: 16.1, current_a: 35.0}   # full thrust, paper
  joint_actuator:
    motor_constant_nm_per_a: 0.025
    gear_ratio: 9.0
    winding_resistance_ohm: 0.3           # assumption
