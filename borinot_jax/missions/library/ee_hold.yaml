# Borinot paper, experiment E3: limb as an arm, dynamic manipulation. The end effector is
# held at a fixed point for 0.5 s while the platform is demanded a 45 deg pitch (so it cannot
# hover: it follows a gravity-governed arc and the task happens near its apex).
# Source: ../shared/docs/paper_experiments.md (E3).
name: ee_hold
description: End effector held at (0.8, -0.06, 0.4) m for 0.5 s with the base pitched 45 deg.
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
  - {name: approach, duration_s: 1.2, kind: navigation}
  - name: hold_ee
    duration_s: 0.5
    kind: task
    costs:
      ee_position: {kind: frame_translation, frame: flying_arm_2__ee, weight: 5000, position_m: [0.8, -0.0593, 0.4]}
      ee_velocity: {kind: frame_velocity, frame: flying_arm_2__ee, weight: 500,
                    activation_weights: {linear: 1, angular: 0}}
      base_pitch: {kind: frame_rotation, frame: borinot__base_link, weight: 200, orientation_rpy_deg: [0, 45, 0]}
  - {name: leave, duration_s: 1.2, kind: navigation}
  - name: hover
    duration_s: 0.5
    kind: task
    costs:
      base_placement: {kind: frame_placement, frame: borinot__base_link, weight: 2000, position_m: [1.6, 0, 0]}
      base_velocity: {kind: frame_velocity, frame: borinot__base_link, weight: 1000}
      tail_down: {kind: joint_position, weight: 1000}   # tail stretched down at the waypoints
solver: {max_iter: 300}
