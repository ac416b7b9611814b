# Take off: climb 1 m in 1.5 s and hover there for 1 s, tail stretched down.
name: hover
description: Climb 1 m in 1.5 s and hover 1 s.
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
  reg_control: {kind: control, weight: 0.01, ref: hover}
stages:
  - {name: climb, duration_s: 1.5, kind: navigation}
  - name: hover
    duration_s: 1.0
    kind: task
    costs:
      base_placement: {kind: frame_placement, frame: borinot__base_link, weight: 2000, position_m: [0, 0, 1]}
      base_velocity: {kind: frame_velocity, frame: borinot__base_link, weight: 1000}
      tail_down: {kind: joint_position, weight: 1000}   # tail stretched down at the waypoints
solver: {max_iter: 200}
