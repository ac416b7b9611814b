# Random campaign mission (benchmarks/campaign.py): seed 102, problem 58, goal, structure euler:100 (bucket 100), N 97, dt 0.02 s.
name: campaign_s102_00058
description: random goal mission 58 of campaign seed 102 (euler, N 97, dt 0.02 s)
robot: borinot
dt_s: 0.02
integrator: euler
initial_state:
  base_position_m: [1.060686, -1.841399, 2.182551]
  base_orientation_rpy_deg: [27.841, -25.707, 146.929]
  joints_rad: {flying_arm_2__j_bl_link1: 0.13763, flying_arm_2__j_link1_link2: -0.027626}
  base_linear_velocity_mps: [-1.7302, -1.132661, 0.268388]
  base_angular_velocity_radps: [-0.802026, 0.027515, -0.326766]
  joint_velocities_radps: {flying_arm_2__j_bl_link1: -0.946367, flying_arm_2__j_link1_link2: 0.678156}
defaults:
  reg_state: {kind: state, weight: 0.080189, ref: initial}
  limits_state:
    kind: joint_position
    weight: 434.708738
    activation: barrier
    lower_rad: {flying_arm_2__j_bl_link1: -1.5, flying_arm_2__j_link1_link2: -2.93}
    upper_rad: {flying_arm_2__j_bl_link1: 1.5, flying_arm_2__j_link1_link2: 2.93}
  reg_control: {kind: control, weight: 0.003446, ref: hover}
stages:
- {name: to_target, duration_s: 1.66, kind: navigation}
- name: hold
  duration_s: 0.28
  kind: task
  costs:
    base_placement:
      kind: frame_placement
      frame: borinot__base_link
      weight: 6712.462711
      position_m: [-4.704958, -0.446861, 8.293066]
      orientation_rpy_deg: [0.0, 0.0, -49.112]
    base_velocity:
      kind: frame_velocity
      frame: borinot__base_link
      weight: 878.071869
      linear_mps: [0.0, 0.0, 0.0]
    tail_down: {kind: joint_position, weight: 8822.799609}
solver: {kind: box_fddp, max_iter: 200, th_stop: 5.0e-05}
initial_guess: {controls: hover, states: initial}
