# Random campaign mission (benchmarks/campaign.py): seed 100, problem 382, waypoint, structure euler:300 (bucket 100), N 284, dt 0.02 s.
name: campaign_s100_00382
description: random waypoint mission 382 of campaign seed 100 (euler, N 284, dt 0.02 s)
robot: borinot
dt_s: 0.02
integrator: euler
initial_state:
  base_position_m: [-1.665076, 0.891532, 0.609649]
  base_orientation_rpy_deg: [-11.963, 0.006, -96.763]
  joints_rad: {flying_arm_2__j_bl_link1: 0.442848, flying_arm_2__j_link1_link2: -0.153107}
  base_linear_velocity_mps: [0.440966, -1.912976, 1.649832]
  base_angular_velocity_radps: [0.889972, -0.665099, 0.716625]
  joint_velocities_radps: {flying_arm_2__j_bl_link1: -0.184805, flying_arm_2__j_link1_link2: -0.349895}
defaults:
  reg_state: {kind: state, weight: 0.054179, ref: initial}
  limits_state:
    kind: joint_position
    weight: 299.876792
    activation: barrier
    lower_rad: {flying_arm_2__j_bl_link1: -1.5, flying_arm_2__j_link1_link2: -2.93}
    upper_rad: {flying_arm_2__j_bl_link1: 1.5, flying_arm_2__j_link1_link2: 2.93}
  reg_control: {kind: control, weight: 0.039741, ref: hover}
stages:
- {name: to_waypoint, duration_s: 1.6, kind: navigation}
- name: waypoint
  duration_s: 0.0
  kind: task
  costs:
    base_placement:
      kind: frame_placement
      frame: borinot__base_link
      weight: 11040.706181
      position_m: [-1.680591, 2.68993, 2.617178]
      orientation_rpy_deg: [0.0, 0.0, 1.814]
    base_velocity:
      kind: frame_velocity
      frame: borinot__base_link
      weight: 2962.204567
      linear_mps: [-0.034626, 0.896381, -1.008459]
    tail_down: {kind: joint_position, weight: 205.676319}
- {name: to_target, duration_s: 2.42, kind: navigation}
- name: hold
  duration_s: 1.66
  kind: task
  costs:
    base_placement:
      kind: frame_placement
      frame: borinot__base_link
      weight: 1660.99531
      position_m: [-2.528153, 3.262828, 4.970358]
      orientation_rpy_deg: [0.0, 0.0, 0.758]
    base_velocity:
      kind: frame_velocity
      frame: borinot__base_link
      weight: 1479.307884
      linear_mps: [0.0, 0.0, 0.0]
    tail_down: {kind: joint_position, weight: 653.441527}
solver: {kind: box_fddp, max_iter: 200, th_stop: 5.0e-05}
initial_guess: {controls: hover, states: initial}
