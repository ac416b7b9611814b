# The tail's mass and link lengths that minimise the electrical energy of sagittal_1.6 while
# keeping the shoulder torque within its 2.5 N m bound (SLSQP through the solver's implicit
# adjoint, from the nominal tail; a coarse Sobol sweep first shows the landscape).
name: tail_design
description: Tail mass and link lengths minimising the energy of sagittal_1.6 with |tau_1| <= 2.5 N m.
missions:
  - {mission: sagittal_1.6}
parameters:
  link2_mass: {kind: link_mass, joint: flying_arm_2__j_link1_link2, bounds: [0.05, 0.4], unit: kg}
  link1_length: {kind: link_length, joint: flying_arm_2__j_bl_link1, bounds: [0.10, 0.25], unit: m}
  link2_length: {kind: link_length, joint: flying_arm_2__j_link1_link2, to: flying_arm_2__ee, bounds: [0.08, 0.25], unit: m}
metrics: [cost, energy_j, peak_power_w, peak_torque_flying_arm_2__j_bl_link1_nm, peak_tilt_deg]
sweep: {kind: sobol, samples: 8, seed: 0}
optimise:
  objective: {energy_j: 1.0}
  constraints: {peak_torque_flying_arm_2__j_bl_link1_nm: {max: 2.5}}
  start: nominal
  max_iter: 15
solver: {max_iter: 150, th_stop: 1.0e-12}
batch: 8
