# sagittal_tail_2.0: sagittal_2.0 with the rotor thrust's deviation from hover priced 100x a joint torque
# (activation_weights of reg_control: thrusts 100, torques 1, i.e. 1 per N^2 against 0.01 per (N m)^2):
# the setting of benchmarks/paper_tail_sweep.py that reproduces the paper's E1/E2 tail claims
# (benchmarks/RESULTS.md "E1/E2 reproduced"). Everything else as in the bundled mission:
# Borinot paper, experiment E1/E2: limb as a tail, sagittal (XZ) plane: the limb swings in the plane of motion.
# Start hovering with the tail stretched down; fly to a waypoint 5 m away along +x in
# 2.0 s, hold it 0.6 s, fly back in 2.0 s, hover 0.5 s. The tail is stretched down at every
# waypoint; in between it is free (weakly regularized) for the optimizer to use.
# Source: ../shared/docs/paper_experiments.md (E1, E2).
name: sagittal_tail_2.0
description: 5 m along +x in 2.0 s, hold 0.6 s, back in 2.0 s, hover 0.5 s (tail down at the waypoints). Thrust priced 100x joint torque (tail assistance).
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
  reg_control: {kind: control, weight: 0.01, ref: hover, activation_weights: {thrusts: 100, torques: 1}}
stages:
  - {name: to_waypoint, duration_s: 2.0, kind: navigation}
  - name: hold_waypoint
    duration_s: 0.6
    kind: task
    costs:
      base_placement: {kind: frame_placement, frame: borinot__base_link, weight: 2000, position_m: [5, 0, 0]}
      base_velocity: {kind: frame_velocity, frame: borinot__base_link, weight: 1000}
      tail_down: {kind: joint_position, weight: 1000}   # tail stretched down at the waypoints
  - {name: back, duration_s: 2.0, kind: navigation}
  - name: hover
    duration_s: 0.5
    kind: task
    costs:
      base_placement: {kind: frame_placement, frame: borinot__base_link, weight: 2000, position_m: [0, 0, 0]}
      base_velocity: {kind: frame_velocity, frame: borinot__base_link, weight: 1000}
      tail_down: {kind: joint_position, weight: 1000}   # tail stretched down at the waypoints
solver: {max_iter: 300}
