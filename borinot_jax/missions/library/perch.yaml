# Perching (issue 18): fly the end effector onto a point of a wall 30 cm ahead, hold it there
# for 1 s while the base holds its place (a rigid point contact: the arm's tip cannot move),
# let go and fly back. The touch-down is an impact at the end of the last free node (the
# tip's velocity into the wall is stopped), so the touch waypoint is the first contact node.
# While perched the tip pushes 5 N into the wall (a contact_force term) inside a friction
# cone of mu = 0.5 with at least 1 N of normal force (a friction_cone barrier): the wall
# only pushes, and the tip does not slide. The contact itself is bilateral (rigid).
name: perch
description: End effector onto a wall point at (0.40, -0.06, -0.30) m, pushing 5 N for 1 s, then back to the origin.
robot: borinot
dt_s: 0.02
integrator: euler
initial_state: {joints_rad: [0.6, -1.0]}    # hovering at the origin, the arm reaching forward and down
contacts:
  tip: {frame: flying_arm_2__ee, type: point, axes: world, position_m: [0.40, -0.0593, -0.30], baumgarte_gains: [0, 20]}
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
  - {name: approach, duration_s: 0.8, kind: navigation}
  - name: touch                        # the first contact node: the tip arrives here
    duration_s: 0
    kind: task
    contacts: [tip]
    costs:
      tip_position: {kind: frame_translation, frame: flying_arm_2__ee, weight: 5000, position_m: [0.40, -0.0593, -0.30]}
      # the wall only pushes from the first contact node on (without it the plan pulled 27 N here)
      no_slip: {kind: friction_cone, contact: tip, weight: 1000, friction_coefficient: 0.5, normal: [-1, 0, 0], min_normal_force_n: 1}
  - name: perch
    duration_s: 1.0
    kind: task
    contacts: [tip]
    costs:
      base_placement: {kind: frame_placement, frame: borinot__base_link, weight: 500, position_m: [0.25, 0, 0.02]}
      push: {kind: contact_force, contact: tip, weight: 1, force_n: [-5, 0, 0]}     # the wall's force on the tip [N], world
      no_slip: {kind: friction_cone, contact: tip, weight: 1000, friction_coefficient: 0.5, normal: [-1, 0, 0], min_normal_force_n: 1}
  - {name: leave, duration_s: 0.8, kind: navigation}
  - name: hover
    duration_s: 0.5
    kind: task
    costs:
      base_placement: {kind: frame_placement, frame: borinot__base_link, weight: 2000, position_m: [0, 0, 0]}
      base_velocity: {kind: frame_velocity, frame: borinot__base_link, weight: 1000}
solver: {max_iter: 300}
