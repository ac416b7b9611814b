"""PX4's uORB messages as DDS types: hand-written IDL structs that mirror the pinned px4_msgs.

PX4's uXRCE-DDS client publishes and subscribes uORB topics through the Micro XRCE-DDS Agent on
the companion computer; any DDS participant with the same type names and layouts can join.
The structs below mirror `px4_msgs` ``release/1.15`` field for field (the ``.msg`` text is pinned
in ``px4_msgs/``; ``tests/runtime/test_px4_dds.py`` checks names, order, types and lengths
against it). Type names follow ROS 2's mangling, ``px4_msgs::msg::dds_::<Name>_``; DDS topic
names are ROS 2's ``rt/`` + the PX4 topic (:func:`dds_topic`).

Frames on this side are PX4's: world NED, body FRD, quaternions Hamilton (w, x, y, z),
timestamps in microseconds. :mod:`borinot_runtime.frames` converts to ours (ENU/FLU).
"""

# No `from __future__ import annotations`: cyclonedds reads the resolved annotations.
from dataclasses import dataclass, field

from cyclonedds.idl import IdlStruct
from cyclonedds.idl import types as t

PX4_MSGS_RELEASE = "release/1.15"
PX4_MSGS_COMMIT = "a1045ec4feb6d709bdecaf3895f1d5b43a5dabb8"


def _type_name(name: str) -> str:
    return f"px4_msgs::msg::dds_::{name}_"


def dds_topic(px4_topic: str, namespace: str = "") -> str:
    """The DDS topic of a PX4 topic, e.g. ``/fmu/out/vehicle_odometry`` ->
    ``rt/fmu/out/vehicle_odometry`` (``namespace``: PX4's ``UXRCE_DDS_NS``, prefixed)."""
    ns = f"/{namespace.strip('/')}" if namespace.strip("/") else ""
    return "rt" + ns + "/" + px4_topic.lstrip("/")


def _zeros(n: int, dtype=float):
    return field(default_factory=lambda: [dtype(0)] * n)


@dataclass
class VehicleOdometry(IdlStruct, typename=_type_name("VehicleOdometry")):
    """PX4's EKF estimate: position and attitude in ``pose_frame`` (NED), velocity in
    ``velocity_frame``, body rates in FRD; NaN where invalid."""

    timestamp: t.uint64 = 0
    timestamp_sample: t.uint64 = 0
    pose_frame: t.uint8 = 0
    position: t.array[t.float32, 3] = _zeros(3)
    q: t.array[t.float32, 4] = _zeros(4)
    velocity_frame: t.uint8 = 0
    velocity: t.array[t.float32, 3] = _zeros(3)
    angular_velocity: t.array[t.float32, 3] = _zeros(3)
    position_variance: t.array[t.float32, 3] = _zeros(3)
    orientation_variance: t.array[t.float32, 3] = _zeros(3)
    velocity_variance: t.array[t.float32, 3] = _zeros(3)
    reset_counter: t.uint8 = 0
    quality: t.int8 = 0

    POSE_FRAME_NED = 1
    VELOCITY_FRAME_NED = 1
    VELOCITY_FRAME_BODY_FRD = 3


@dataclass
class VehicleStatus(IdlStruct, typename=_type_name("VehicleStatus")):
    """Commander's state: arming state and the active navigation state (mode)."""

    timestamp: t.uint64 = 0
    armed_time: t.uint64 = 0
    takeoff_time: t.uint64 = 0
    arming_state: t.uint8 = 0
    latest_arming_reason: t.uint8 = 0
    latest_disarming_reason: t.uint8 = 0
    nav_state_timestamp: t.uint64 = 0
    nav_state_user_intention: t.uint8 = 0
    nav_state: t.uint8 = 0
    executor_in_charge: t.uint8 = 0
    valid_nav_states_mask: t.uint32 = 0
    can_set_nav_states_mask: t.uint32 = 0
    failure_detector_status: t.uint16 = 0
    hil_state: t.uint8 = 0
    vehicle_type: t.uint8 = 0
    failsafe: bool = False
    failsafe_and_user_took_over: bool = False
    failsafe_defer_state: t.uint8 = 0
    gcs_connection_lost: bool = False
    gcs_connection_lost_counter: t.uint8 = 0
    high_latency_data_link_lost: bool = False
    is_vtol: bool = False
    is_vtol_tailsitter: bool = False
    in_transition_mode: bool = False
    in_transition_to_fw: bool = False
    system_type: t.uint8 = 0
    system_id: t.uint8 = 0
    component_id: t.uint8 = 0
    safety_button_available: bool = False
    safety_off: bool = False
    power_input_valid: bool = False
    usb_connected: bool = False
    open_drone_id_system_present: bool = False
    open_drone_id_system_healthy: bool = False
    parachute_system_present: bool = False
    parachute_system_healthy: bool = False
    avoidance_system_required: bool = False
    avoidance_system_valid: bool = False
    rc_calibration_in_progress: bool = False
    calibration_enabled: bool = False
    pre_flight_checks_pass: bool = False

    ARMING_STATE_DISARMED = 1
    ARMING_STATE_ARMED = 2
    NAVIGATION_STATE_MANUAL = 0
    NAVIGATION_STATE_POSCTL = 2
    NAVIGATION_STATE_OFFBOARD = 14


@dataclass
class BatteryStatus(IdlStruct, typename=_type_name("BatteryStatus")):
    """The battery monitor (PX4 publishes it at 1 Hz by default); volts, amperes."""

    timestamp: t.uint64 = 0
    connected: bool = False
    voltage_v: t.float32 = 0.0
    voltage_filtered_v: t.float32 = 0.0
    current_a: t.float32 = 0.0
    current_filtered_a: t.float32 = 0.0
    current_average_a: t.float32 = 0.0
    discharged_mah: t.float32 = 0.0
    remaining: t.float32 = 0.0
    scale: t.float32 = 0.0
    time_remaining_s: t.float32 = 0.0
    temperature: t.float32 = 0.0
    cell_count: t.uint8 = 0
    source: t.uint8 = 0
    priority: t.uint8 = 0
    capacity: t.uint16 = 0
    cycle_count: t.uint16 = 0
    average_time_to_empty: t.uint16 = 0
    serial_number: t.uint16 = 0
    manufacture_date: t.uint16 = 0
    state_of_health: t.uint16 = 0
    max_error: t.uint16 = 0
    id: t.uint8 = 0
    interface_error: t.uint16 = 0
    voltage_cell_v: t.array[t.float32, 14] = _zeros(14)
    max_cell_voltage_delta: t.float32 = 0.0
    is_powering_off: bool = False
    is_required: bool = False
    faults: t.uint16 = 0
    custom_faults: t.uint32 = 0
    warning: t.uint8 = 0
    mode: t.uint8 = 0
    average_power: t.float32 = 0.0
    available_energy: t.float32 = 0.0
    full_charge_capacity_wh: t.float32 = 0.0
    remaining_capacity_wh: t.float32 = 0.0
    design_capacity: t.float32 = 0.0
    average_time_to_full: t.uint16 = 0
    over_discharge_count: t.uint16 = 0
    nominal_voltage: t.float32 = 0.0


@dataclass
class OffboardControlMode(IdlStruct, typename=_type_name("OffboardControlMode")):
    """The offboard proof of life; ``direct_actuator``: PX4 takes ActuatorMotors as is."""

    timestamp: t.uint64 = 0
    position: bool = False
    velocity: bool = False
    acceleration: bool = False
    attitude: bool = False
    body_rate: bool = False
    thrust_and_torque: bool = False
    direct_actuator: bool = False


@dataclass
class ActuatorMotors(IdlStruct, typename=_type_name("ActuatorMotors")):
    """Per-motor commands in [-1, 1] (non-reversible motors: [0, 1]); NaN stops a motor."""

    timestamp: t.uint64 = 0
    timestamp_sample: t.uint64 = 0
    reversible_flags: t.uint16 = 0
    control: t.array[t.float32, 12] = _zeros(12)

    NUM_CONTROLS = 12


@dataclass
class VehicleCommand(IdlStruct, typename=_type_name("VehicleCommand")):
    """A MAVLink-style command to the commander (arm, mode, ...)."""

    timestamp: t.uint64 = 0
    param1: t.float32 = 0.0
    param2: t.float32 = 0.0
    param3: t.float32 = 0.0
    param4: t.float32 = 0.0
    param5: t.float64 = 0.0
    param6: t.float64 = 0.0
    param7: t.float32 = 0.0
    command: t.uint32 = 0
    target_system: t.uint8 = 0
    target_component: t.uint8 = 0
    source_system: t.uint8 = 0
    source_component: t.uint16 = 0
    confirmation: t.uint8 = 0
    from_external: bool = False

    VEHICLE_CMD_DO_SET_MODE = 176
    ORB_QUEUE_LENGTH = 8  # PX4's subscriber keeps this many (a mode request right after an arm is not lost)
    VEHICLE_CMD_COMPONENT_ARM_DISARM = 400


#: the topics the runtime uses: (PX4 topic, type, direction seen from PX4)
TOPICS = {
    "odometry": ("/fmu/out/vehicle_odometry", VehicleOdometry),
    "status": ("/fmu/out/vehicle_status", VehicleStatus),
    "battery": ("/fmu/out/battery_status", BatteryStatus),
    "offboard_control_mode": ("/fmu/in/offboard_control_mode", OffboardControlMode),
    "actuator_motors": ("/fmu/in/actuator_motors", ActuatorMotors),
    "vehicle_command": ("/fmu/in/vehicle_command", VehicleCommand),
}
