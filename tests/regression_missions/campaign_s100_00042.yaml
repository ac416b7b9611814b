# Random campaign mission (benchmarks/campaign.py): seed 100, problem 42, goal, structure euler:100 (bucket 100), N 77, dt 0.04 s.
name: campaign_s100_00042
description: random goal mission 42 of campaign seed 100 (euler, N 77, dt 0.04 s)
robot: borinot
dt_s: 0.04
integrator: euler
initial_state:
  base_position_m: [-1.144395, -1.180325, 2.557814]
  base_orientation_rpy_deg: [-17.271, 9.976, 27.416]
  joints_rad: {flying_arm_2__j_bl_link1: -0.408986, flying_arm_2__j_link1_link2: -1.1307}
  base_linear_velocity_mps: [-1.046143, 0.301598, -0.601636]
  base_angular_velocity_radps: [0.633821, 0.240032, 0.284496]
  joint_velocities_radps: {flying_arm_2__j_bl_link1: -0.20866, flying_arm_2__j_link1_link2: -0.207574}
defaults:
  reg_state: {kind: state, weight: 0.011836, ref: initial}
  limits_state:
    kind: joint_position
    weight: 16.712405
    activation: barrier
    lower_rad: {flying_arm_2__j_bl_link1: -1.5, flying_arm_2__j_link1_link2: -2.93}
    upper_rad: {flying_arm_2__j_bl_link1: 1.5, flying_arm_2__j_link1_link2: 2.93}
  reg_control: {kind: control, weight: 0.002804, ref: hover}
stages:
- {name: to_target, duration_s: 2.4, kind: navigation}
- name: hold
  duration_s: 0.68
  kind: task
  costs:
    base_placement:
      kind: frame_placement
      frame: borinot__base_link
      weight: 5722.89545
      position_m: [0.089598, -0.764386, 6.777013]
      orientation_rpy_deg: [0.0, 0.0, 34.757]
    base_velocity:
      kind: frame_velocity
      frame: borinot__base_link
      weight: 6125.167644
      linear_mps: [0.0, 0.0, 0.0]
    tail_down: {kind: joint_position, weight: 5978.683461}
solver: {kind: box_fddp, max_iter: 200, th_stop: 5.0e-05}
initial_guess: {controls: hover, states: initial}
