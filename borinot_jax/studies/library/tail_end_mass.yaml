# When does tail assistance start to pay? A sweep of a point mass at the tail's end
# (frame flying_arm_2__ee, on link 2) for the fast sagittal manoeuvre of the paper (E1/E2):
# the optimum's cost, electrical energy, joint-1 torque and tilt against the added mass,
# each with its gradient through the solver. Reported, not tuned.
name: tail_end_mass
description: Sweep of a tip mass at the tail's end on sagittal_1.6 (does a heavier tail pay?).
missions:
  - {mission: sagittal_1.6}
parameters:
  tip_mass: {kind: end_mass, frame: flying_arm_2__ee, bounds: [0.0, 0.4], unit: kg}
metrics: [cost, energy_j, peak_power_w, peak_torque_flying_arm_2__j_bl_link1_nm, peak_tilt_deg]
sweep: {kind: grid, points: 9}
gradient_check: {at: [nominal], step: 1.0e-4}
solver: {max_iter: 150, th_stop: 1.0e-12}
batch: 9
