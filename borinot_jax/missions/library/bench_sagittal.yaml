# The benchmark mission: our fixed comparison point with Crocoddyl (must not change).
# Specification: issue "Missions", item 5; built independently for Crocoddyl in
# borinot_jax/reference/bench_sagittal.py and compared in tests/test_missions.py.
name: bench_sagittal
description: >-
  5 m sagittal displacement and back (2.0 s legs, 0.6 s hold, 0.5 s hover); Crocoddyl
  comparison problem (255 running nodes).
robot: borinot
dt_s: 0.02
integrator: euler
initial_state: {}                      # hover pose at the origin: identity, joints 0, at rest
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
  - {name: nav_wp, duration_s: 2.0, kind: navigation}
  - name: hold_wp
    duration_s: 0.6
    kind: task
    costs:
      base_placement: {kind: frame_placement, frame: borinot__base_link, weight: 2000, position_m: [5, 0, 0]}
      base_velocity: {kind: frame_velocity, frame: borinot__base_link, weight: 1000}
  - {name: nav_back, duration_s: 2.0, kind: navigation}
  - name: hover
    duration_s: 0.5
    kind: task
    costs:
      base_placement: {kind: frame_placement, frame: borinot__base_link, weight: 2000, position_m: [0, 0, 0]}
      base_velocity: {kind: frame_velocity, frame: borinot__base_link, weight: 1000}
solver: {max_iter: 200}
