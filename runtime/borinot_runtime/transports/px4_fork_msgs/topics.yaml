# microRTPS topic ids of hidro-iri/PX4-Autopilot@motor_control fc97e4a56b: the order of its
# msg/tools/urtps_bridge_topics.yaml, id = index + 1 (microRTPS_client.cpp.em: msgs[0].index(topic) + 1)
format: borinot-px4-fork-topics/1
source: hidro-iri/PX4-Autopilot@fc97e4a56b6f959a29029df3243dff9a871ac999 msg/tools/urtps_bridge_topics.yaml
topics:
  timesync_status: 1
  timesync: 2
  vehicle_local_position: 3
  vehicle_attitude: 4
  vehicle_angular_velocity: 5
  vehicle_control_mode: 6
  vehicle_command: 7
  offboard_control_mode: 8
  actuator_direct_control: 9
  vehicle_local_position_setpoint: 10
  trajectory_setpoint: 11
  vehicle_land_detected: 12
  battery_status: 13
