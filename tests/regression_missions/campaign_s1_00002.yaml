# Random campaign mission (benchmarks/campaign.py): seed 1, problem 2, goal, structure euler:200 (bucket 100), N 194, dt 0.02 s.
name: campaign_s1_00002
description: random goal mission 2 of campaign seed 1 (euler, N 194, dt 0.02 s)
robot: borinot
dt_s: 0.02
integrator: euler
initial_state:
  base_position_m: [-0.891906, 1.28765, 0.14925]
  base_orientation_rpy_deg: [-18.908, -20.04, -27.905]
  joints_rad: {flying_arm_2__j_bl_link1: 1.162428, flying_arm_2__j_link1_link2: -0.558868}
  base_linear_velocity_mps: [1.634907, -1.343991, -0.026282]
  base_angular_velocity_radps: [0.306872, 0.039904, -0.765736]
  joint_velocities_radps: {flying_arm_2__j_bl_link1: 0.748726, flying_arm_2__j_link1_link2: 0.384788}
defaults:
  reg_state: {kind: state, weight: 0.034622, ref: initial}
  limits_state:
    kind: joint_position
    weight: 943.67862
    activation: barrier
    lower_rad: {flying_arm_2__j_bl_link1: -1.5, flying_arm_2__j_link1_link2: -2.93}
    upper_rad: {flying_arm_2__j_bl_link1: 1.5, flying_arm_2__j_link1_link2: 2.93}
  reg_control: {kind: control, weight: 0.050724, ref: hover}
stages:
- {name: to_target, duration_s: 3.12, kind: navigation}
- name: hold
  duration_s: 0.76
  kind: task
  costs:
    base_placement:
      kind: frame_placement
      frame: borinot__base_link
      weight: 11277.947422
      position_m: [5.879444, 8.415888, 1.17643]
      orientation_rpy_deg: [0.0, 0.0, -46.402]
    base_velocity:
      kind: frame_velocity
      frame: borinot__base_link
      weight: 1938.831293
      linear_mps: [0.0, 0.0, 0.0]
    tail_down: {kind: joint_position, weight: 220.460736}
solver: {kind: box_fddp, max_iter: 200, th_stop: 5.0e-05}
initial_guess: {controls: hover, states: initial}
