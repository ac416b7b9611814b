# Fly through a narrow gate at speed (eagle-mpc's hexacopter370 "passthrough", on Borinot):
# reach 1 m height, then cross the gate at (6, 0, 1) m rolled 90 deg (knife edge) at 5 m/s
# along the body x axis (velocities are LOCAL), then stop at (11, 0, 1) m.
# Source: ../shared/docs/eagle_mpc.md section 2.2.
name: passthrough
description: Through a gate at (6, 0, 1) m rolled 90 deg at 5 m/s, then stop at (11, 0, 1) m.
robot: borinot
dt_s: 0.02
integrator: euler
initial_state: {}                      # hovering at the origin, tail stretched down (joints 0)
defaults:
  reg_state: {kind: state, weight: 0.1, ref: initial}
  limits_state:
    kind: joint_position
    weight: 100
    activation: barrier
    lower_rad: {flying_arm_2__j_bl_link1: -1.5, flying_arm_2__j_link1_link2: -2.93}
    upper_rad: {flying_arm_2__j_bl_link1: 1.5, flying_arm_2__j_link1_link2: 2.93}
  reg_control: {kind: control, weight: 0.1, ref: hover}
stages:
  - {name: climb, duration_s: 2.0, kind: navigation}
  - name: wp_start
    duration_s: 0.0
    kind: task
    costs:
      base_placement: {kind: frame_placement, frame: borinot__base_link, weight: 1000, position_m: [0, 0, 1]}
      base_velocity: {kind: frame_velocity, frame: borinot__base_link, weight: 1000}
  - {name: to_gate, duration_s: 1.4, kind: navigation}
  - name: gate
    duration_s: 0.0
    kind: task
    costs:
      base_placement: {kind: frame_placement, frame: borinot__base_link, weight: 2000, position_m: [6, 0, 1],
                       orientation_rpy_deg: [90, 0, 0]}
      base_velocity: {kind: frame_velocity, frame: borinot__base_link, weight: 2000, linear_mps: [5, 0, 0]}
  - {name: brake, duration_s: 1.5, kind: navigation}
  - name: stop
    duration_s: 0.0
    kind: task
    costs:
      base_placement: {kind: frame_placement, frame: borinot__base_link, weight: 2000, position_m: [11, 0, 1]}
      base_velocity: {kind: frame_velocity, frame: borinot__base_link, weight: 1000}
solver: {max_iter: 300}
