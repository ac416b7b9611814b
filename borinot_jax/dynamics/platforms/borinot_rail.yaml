# Borinot on the paper's vertical guide rail (E4, jump-and-fly; issue 18): the flying_arm_2
# limb used as a leg, the robot fixed to a carriage that slides along a vertical rail. The
# carriage's ~700 g (the paper: "the carrier's weight (around 700 g)"; hover with it = 927 W)
# is a point mass at the base origin: on the rail the base cannot rotate, so only its mass
# matters. The rail itself is a contact of the mission (a placement contact with its z row
# free, `free_axes: [z]`), not part of the robot. The leg's joints are driven at the paper's full
# torque, 2.7 N m (ODRI 0.025 N m/A x 9 x 12 A). The URDF's 100 g end mass stands for the
# Solo-12 terminal link with its rubber boot (an approximation: the paper gives no leg mass).
name: borinot_rail
extends: borinot
description: >-
  Borinot with its 2-DoF limb as a leg, on a vertical rail carriage of 0.7 kg (moving mass
  3.640538 kg); limb torques to 2.7 N m.
joint_torque_bounds_nm:
  default: 2.7
payloads:
  - {name: rail_carriage, mass_kg: 0.7}
