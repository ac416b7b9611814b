# The paper's experiment E4 (issue 18), the limb as a leg: jump-and-fly on a vertical rail.
# Robot borinot_rail (Borinot + its 0.7 kg carriage: 3.64 kg moving). The base slides on a
# vertical rail (a placement contact free along z); the folded leg's foot stands on the
# ground (a point contact; its y row is free: the planar leg cannot load it). The rotors'
# thrust is held at 70 % of the moving weight (stage thrust bounds), so in flight the robot
# falls at 30 % of g. Push: both leg joints near full torque (2.7 N m) until take-off;
# flight: the leg to a semi-folded pose; touch-down: the impact map stops the foot on the
# ground at the touch node; landing: the leg holds the body near semi-folded (a medium
# impedance as the plan's own feedback), the ground only pushing (friction cone).
# The schedule (push 0.14 s, flight 0.97 s) is the paper's policy simulated open loop
# (benchmarks/paper_e4.py). The warm start is that policy (full torque until the knee is
# stretched, then a PD to the semi-folded pose) rolled out through this mission's own
# contact dynamics and schedule (`python benchmarks/paper_e4.py --write-guesses`): from x0 at
# every node, or from the stages' commanded controls rolled out, the solver does not find
# the jump (the free leg flails in flight and the touch-down node misses the ground).
name: jump_70
description: Jump-and-fly on the vertical rail, thrust held at 70 % of the moving weight (3.64 kg).
robot: borinot_rail
dt_s: 0.01
integrator: euler
initial_state: {base_position_m: [0, 0, 0.2527948], joints_rad: [0.8, -1.6]}   # the foot at z = 0
contacts:
  rail: {frame: borinot__base_link, type: placement, axes: world, free_axes: [z], baumgarte_gains: [0, 20]}
  foot: {frame: flying_arm_2__ee, type: point, axes: world, free_axes: [y], baumgarte_gains: [0, 20]}
defaults:
  reg_state: {kind: state, weight: 0.1, activation_weights: {base_position: 0, base_orientation: 0, joints: 0,
                                                               base_linear_velocity: 0, base_angular_velocity: 0, joint_velocities: 1}}
  reg_control: {kind: control, weight: 1, ref: {thrusts_n: 4.1666, torques_nm: 0}}
  limits:
    kind: joint_position
    weight: 10000
    activation: barrier
    lower_rad: {flying_arm_2__j_bl_link1: -0.2, flying_arm_2__j_link1_link2: -2.0}
    upper_rad: {flying_arm_2__j_bl_link1: 1.5, flying_arm_2__j_link1_link2: -0.2}
stages:
  - name: push                      # near full torque, the foot on the ground
    duration_s: 0.14
    contacts: [rail, foot]
    thrust_bounds_n: [4.1666, 4.1666]
    costs:
      reg_control: {kind: control, weight: 10, ref: {thrusts_n: 4.1666, torques_nm: [-2.7, 2.7]}}
      ground: {kind: friction_cone, contact: foot, weight: 1000, friction_coefficient: 1.0}
  - name: flight                    # the leg to a semi-folded pose
    duration_s: 0.97
    contacts: [rail]
    thrust_bounds_n: [4.1666, 4.1666]
    costs:
      leg: {kind: joint_position, weight: 10, ref_rad: [0.5, -1.0]}
  - name: touch                     # the foot back on the ground: the first landing node
    duration_s: 0
    kind: task
    contacts: [rail, foot]
    thrust_bounds_n: [4.1666, 4.1666]
    costs:
      foot_on_ground: {kind: frame_translation, frame: flying_arm_2__ee, weight: 300000, position_m: [0, 0, 0],
                       activation_weights: [0, 0, 1]}
  - name: land                      # the leg near semi-folded, the ground only pushing
    duration_s: 0.3
    kind: task
    contacts: [rail, foot]
    thrust_bounds_n: [4.1666, 4.1666]
    costs:
      leg: {kind: joint_position, weight: 10, ref_rad: [0.5, -1.0]}
      ground: {kind: friction_cone, contact: foot, weight: 1000, friction_coefficient: 1.0}
      # the foot stays on the ground: the velocity-only Baumgarte term lets a 10 ms Euler
      # step drift it (3 cm over the landing without this term)
      foot_on_ground: {kind: frame_translation, frame: flying_arm_2__ee, weight: 30000, position_m: [0, 0, 0],
                       activation_weights: [0, 0, 1]}
      settle: {kind: frame_velocity, frame: borinot__base_link, weight: 10}
# Crocoddyl's gain rule (the default drops the feedback of free controls on their bound):
# with the default, jump_50 ends at max_iter 300 (cost 16.3203, stop 5.35e-4) where this rule
# converges in 235 iterations; the three jumps keep one rule, so jump_50 and jump_70 still
# share one compiled solver and the E4 tables (benchmarks/RESULTS.md) stand as measured.
solver: {max_iter: 300, bound_feedback: keep}
initial_guess: jump_70_guess.npz   # the paper's policy rolled out (benchmarks/paper_e4.py --write-guesses)
