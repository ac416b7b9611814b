# Random campaign mission (benchmarks/campaign.py): seed 100, problem 353, goal, structure euler:200 (bucket 100), N 186, dt 0.025 s.
name: campaign_s100_00353
description: random goal mission 353 of campaign seed 100 (euler, N 186, dt 0.025 s)
robot: borinot
dt_s: 0.025
integrator: euler
initial_state:
  base_position_m: [-1.866769, -1.341126, 1.176108]
  base_orientation_rpy_deg: [-2.118, -1.241, 95.545]
  joints_rad: {flying_arm_2__j_bl_link1: 1.370594, flying_arm_2__j_link1_link2: -1.452575}
  base_linear_velocity_mps: [0.936954, -0.953031, 1.649725]
  base_angular_velocity_radps: [-0.492432, 0.22204, -0.085071]
  joint_velocities_radps: {flying_arm_2__j_bl_link1: 0.476016, flying_arm_2__j_link1_link2: -0.058317}
defaults:
  reg_state: {kind: state, weight: 0.323097, ref: initial}
  limits_state:
    kind: joint_position
    weight: 14.281972
    activation: barrier
    lower_rad: {flying_arm_2__j_bl_link1: -1.5, flying_arm_2__j_link1_link2: -2.93}
    upper_rad: {flying_arm_2__j_bl_link1: 1.5, flying_arm_2__j_link1_link2: 2.93}
  reg_control: {kind: control, weight: 0.011409, ref: hover}
stages:
- {name: to_target, duration_s: 3.575, kind: navigation}
- name: hold
  duration_s: 1.075
  kind: task
  costs:
    base_placement:
      kind: frame_placement
      frame: borinot__base_link
      weight: 10320.746382
      position_m: [-3.479988, 0.491581, 7.182122]
      orientation_rpy_deg: [0.0, 0.0, -58.206]
    base_velocity:
      kind: frame_velocity
      frame: borinot__base_link
      weight: 940.293314
      linear_mps: [0.0, 0.0, 0.0]
    tail_down: {kind: joint_position, weight: 602.647344}
solver: {kind: box_fddp, max_iter: 200, th_stop: 5.0e-05}
initial_guess: {controls: hover, states: initial}
