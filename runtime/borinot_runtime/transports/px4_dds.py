"""PX4 over uXRCE-DDS (upstream PX4 >= 1.15): the runtime's flight-controller transport.

PX4's ``uxrce_dds_client`` exchanges uORB topics with the Micro XRCE-DDS Agent on the NUC,
which proxies them into a DDS domain; this module joins that domain with Cyclone DDS (the
``cyclonedds`` wheel, no ROS 2) and the IDL types of :mod:`.px4_types`:

=====================================  =====  ==============================================
``/fmu/out/vehicle_odometry``          in     -> :class:`~..interfaces.Odometry` (NED/FRD ->
                                              our world/FLU, :mod:`..frames`)
``/fmu/out/vehicle_status``            in     -> :class:`~..interfaces.FlightStatus`
``/fmu/out/battery_status``            in     -> :class:`~..interfaces.Battery` (the thrust
                                              map's voltage)
``/fmu/in/offboard_control_mode``      out    proof of life, ``direct_actuator = true``
``/fmu/in/actuator_motors``            out    per-motor commands: thrust [N] + battery voltage
                                              -> the thrust map's normalised command [0, 1]
``/fmu/in/vehicle_command``            out    arm / disarm (400), DO_SET_MODE (176)
=====================================  =====  ==============================================

QoS as PX4's bridge wants it (runtime_interfaces.md §1.1): best effort, keep last; PX4's
publishers are transient-local, our readers volatile (they match), our writers volatile.

Safety: ``ActuatorMotors`` is published only while the latest ``VehicleStatus`` says
OFFBOARD (PX4 applies it below the control allocator, even outside offboard on some builds:
PX4 issues #25572, #23720); other calls are counted as ``gated``. Unused controls (rotor
count..12) are NaN, PX4's "motor stopped". PX4 must run with ``THR_MDL_FAC = 0`` (the thrust
map here already inverts the rotor curve).

Set ``CYCLONEDDS_URI`` (or :attr:`Px4DdsOptions.config`) to the agent's interface;
:data:`LOOPBACK_CONFIG` keeps a participant on 127.0.0.1 (tests, the fake PX4).

Not validated without hardware: the agent hop (Fast DDS inside the agent talking to Cyclone),
PX4's timesync of our timestamps, and what reaches the PWM outputs.
"""

from __future__ import annotations

import dataclasses
import threading
from collections.abc import Callable

import numpy as np

from .. import frames
from ..clock import Clock
from ..interfaces import Battery, FlightMode, FlightStatus, Odometry
from ..thrust_map import ThrustMap
from . import px4_types as px
from .px4_link import Px4Link
from .px4_modes import requested_main_mode

#: Cyclone DDS on the loopback interface only, unicast discovery on 127.0.0.1 (no multicast):
#: what the tests and the fake PX4 use, so that nothing leaves the machine.
LOOPBACK_CONFIG = """<CycloneDDS><Domain id="any"><General>
<Interfaces><NetworkInterface name="lo"/></Interfaces><AllowMulticast>false</AllowMulticast>
</General><Discovery><ParticipantIndex>auto</ParticipantIndex><MaxAutoParticipantIndex>60</MaxAutoParticipantIndex>
<Peers><Peer address="127.0.0.1"/></Peers></Discovery></Domain></CycloneDDS>"""

#: PX4 navigation states as our modes (any other: FlightMode.OTHER)
NAV_STATE_MODE = {px.VehicleStatus.NAVIGATION_STATE_MANUAL: FlightMode.MANUAL,
                  px.VehicleStatus.NAVIGATION_STATE_POSCTL: FlightMode.POSITION,
                  px.VehicleStatus.NAVIGATION_STATE_OFFBOARD: FlightMode.OFFBOARD}
MODE_NAV_STATE = {mode: nav for nav, mode in NAV_STATE_MODE.items()}


@dataclasses.dataclass(frozen=True)
class Px4DdsOptions:
    """Settings of the DDS link.

    Attributes:
      domain_id: the agent's DDS domain (PX4's ``UXRCE_DDS_DOM_ID``, default 0).
      namespace: PX4's ``UXRCE_DDS_NS`` topic namespace ("" for none).
      config: a Cyclone DDS XML configuration for this domain (None: ``CYCLONEDDS_URI`` or
        Cyclone's defaults); :data:`LOOPBACK_CONFIG` for 127.0.0.1 only.
      world: our z-up world frame (:class:`~..frames.WorldFrame`).
      motor_index: PX4 motor slot (0-based ``ActuatorMotors.control`` index, i.e.
        ``PWM_MAIN_FUNCn = Motor(i+1)``) of each of our rotors, in the platform file's rotor
        order; None: rotor i is motor i.
      target_system, target_component, source_system, source_component: VehicleCommand ids
        (the Borinot node uses 1, 1, 1, 1).
      accept_non_finite: pass NaN odometry to the slot (the supervisor sees it) instead of
        refusing it.
    """

    domain_id: int = 0
    namespace: str = ""
    config: str | None = None
    world: frames.WorldFrame = frames.WorldFrame.ENU
    motor_index: tuple[int, ...] | None = None
    target_system: int = 1
    target_component: int = 1
    source_system: int = 1
    source_component: int = 1
    accept_non_finite: bool = False


#: history depth of each topic's readers: PX4 queues vehicle commands (ORB_QUEUE_LENGTH), the
#: rest is "latest value"
_DEPTH = {"vehicle_command": px.VehicleCommand.ORB_QUEUE_LENGTH}


def _qos(publisher_of_px4: bool, depth: int = 1):
    from cyclonedds.qos import Policy, Qos

    durability = Policy.Durability.TransientLocal if publisher_of_px4 else Policy.Durability.Volatile
    return Qos(Policy.Reliability.BestEffort, durability, Policy.History.KeepLast(depth))


_domains: dict[int, tuple[str, object, int]] = {}  # domain id -> (config, Domain, users) in this process
_domains_lock = threading.Lock()


def _acquire_domain(domain_id: int, config: str | None) -> None:
    """Configure ``domain_id`` once per process (Cyclone allows one Domain object per id)."""
    if config is None:
        return
    from cyclonedds.domain import Domain

    with _domains_lock:
        if domain_id in _domains:
            known, domain, users = _domains[domain_id]
            if known != config:
                raise ValueError(f"DDS domain {domain_id} is already configured differently in this process")
            _domains[domain_id] = (known, domain, users + 1)
        else:
            _domains[domain_id] = (config, Domain(domain_id, config), 1)


def _release_domain(domain_id: int, config: str | None) -> None:
    if config is None:
        return
    with _domains_lock:
        known, domain, users = _domains[domain_id]
        if users > 1:
            _domains[domain_id] = (known, domain, users - 1)
        else:
            del _domains[domain_id]


class DdsEndpoints:
    """One participant with readers and writers of PX4 topics (both sides use it: the runtime
    reads ``/fmu/out`` and writes ``/fmu/in``; the fake PX4 the reverse)."""

    def __init__(self, options: Px4DdsOptions, read: list[str], write: list[str],
                 history_depth: dict[str, int] | None = None):
        from cyclonedds.domain import DomainParticipant
        from cyclonedds.pub import DataWriter
        from cyclonedds.sub import DataReader
        from cyclonedds.topic import Topic

        # a Domain object configures the domain before the participant joins it (shared per process)
        self._options = options
        _acquire_domain(options.domain_id, options.config)
        self.participant = DomainParticipant(options.domain_id)
        self.readers, self.writers = {}, {}
        depth = _DEPTH | (history_depth or {})
        for key in read + write:
            name, typ = px.TOPICS[key]
            out_of_px4 = name.startswith("/fmu/out/")
            topic = Topic(self.participant, px.dds_topic(name, options.namespace), typ)
            if key in read:
                self.readers[key] = DataReader(self.participant, topic, qos=_qos(False, depth.get(key, 1)))
            else:
                self.writers[key] = DataWriter(self.participant, topic, qos=_qos(out_of_px4, depth.get(key, 1)))

    def matched(self) -> dict[str, int]:
        """Matched peers per endpoint (discovery has completed when every count is >= 1)."""
        out = {k: len(r.get_matched_publications()) for k, r in self.readers.items()}
        return out | {k: len(w.get_matched_subscriptions()) for k, w in self.writers.items()}

    def close(self) -> None:
        self.readers.clear()
        self.writers.clear()
        if self.participant is not None:
            self.participant = None
            _release_domain(self._options.domain_id, self._options.config)


# --- conversions (pure; tested against known rotations) --------------------------------------


def odometry_from_px4(m: px.VehicleOdometry, t_received: float,
                      world: frames.WorldFrame = frames.WorldFrame.ENU) -> Odometry:
    """Our :class:`Odometry` of a PX4 ``VehicleOdometry`` (pose in NED, velocity in NED or
    body FRD); raises ValueError for another frame (FRD world frames have an arbitrary heading)."""
    if m.pose_frame != px.VehicleOdometry.POSE_FRAME_NED:
        raise ValueError(f"pose_frame {m.pose_frame} (only NED = 1 is understood)")
    q_wxyz = np.asarray(m.q, float)
    if m.velocity_frame == px.VehicleOdometry.VELOCITY_FRAME_NED:
        v_body = frames.body_velocity_from_ned(m.velocity, q_wxyz)
    elif m.velocity_frame == px.VehicleOdometry.VELOCITY_FRAME_BODY_FRD:
        v_body = frames.body_vector_from_frd(m.velocity)
    else:
        raise ValueError(f"velocity_frame {m.velocity_frame} (only NED = 1 and BODY_FRD = 3 are understood)")
    if np.all(np.isfinite(q_wxyz)) and np.linalg.norm(q_wxyz) > 0:
        q = frames.attitude_from_ned_frd(q_wxyz, world)
    else:
        q = np.full(4, np.nan)
    return Odometry(position_m=frames.position_from_ned(m.position, world), quaternion_xyzw=q,
                    velocity_mps=v_body, angular_velocity_radps=frames.body_vector_from_frd(m.angular_velocity),
                    t_sample=m.timestamp_sample * 1e-6, t_received=t_received)


def odometry_to_px4(position_m, quaternion_xyzw, velocity_mps, angular_velocity_radps, t_sample: float,
                    world: frames.WorldFrame = frames.WorldFrame.ENU, timestamp_us: int | None = None
                    ) -> px.VehicleOdometry:
    """A PX4 ``VehicleOdometry`` (NED pose, NED velocity, FRD rates) of our state (the fake PX4,
    or motion capture into ``/fmu/in/vehicle_visual_odometry``)."""
    q_wxyz = frames.attitude_to_ned_frd(quaternion_xyzw, world)
    v_ned = frames.quat_wxyz_to_rot(q_wxyz) @ frames.body_vector_to_frd(velocity_mps)
    stamp = int(round(t_sample * 1e6))
    return px.VehicleOdometry(
        timestamp=stamp if timestamp_us is None else int(timestamp_us), timestamp_sample=stamp,
        pose_frame=px.VehicleOdometry.POSE_FRAME_NED,
        position=[float(v) for v in frames.position_to_ned(position_m, world)],
        q=[float(v) for v in q_wxyz], velocity_frame=px.VehicleOdometry.VELOCITY_FRAME_NED,
        velocity=[float(v) for v in v_ned],
        angular_velocity=[float(v) for v in frames.body_vector_to_frd(angular_velocity_radps)],
        position_variance=[0.0] * 3, orientation_variance=[0.0] * 3, velocity_variance=[0.0] * 3,
        reset_counter=0, quality=100)


def status_from_px4(m: px.VehicleStatus, t_received: float) -> FlightStatus:
    return FlightStatus(armed=m.arming_state == px.VehicleStatus.ARMING_STATE_ARMED,
                        mode=NAV_STATE_MODE.get(m.nav_state, FlightMode.OTHER), t_received=t_received)


def battery_from_px4(m: px.BatteryStatus, t_received: float) -> Battery:
    voltage = float(m.voltage_v) if m.voltage_v > 0 else float("nan")  # PX4: 0 if unknown
    current = float(m.current_a) if m.current_a >= 0 else float("nan")  # -1 if unknown
    remaining = float(m.remaining) if m.remaining >= 0 else float("nan")
    return Battery(voltage_v=voltage, current_a=current, remaining=remaining, t_received=t_received)


def vehicle_command(command: int, options: Px4DdsOptions, timestamp_us: int, *params: float) -> px.VehicleCommand:
    p = list(params) + [0.0] * (7 - len(params))
    return px.VehicleCommand(timestamp=timestamp_us, param1=p[0], param2=p[1], param3=p[2], param4=p[3],
                             param5=p[4], param6=p[5], param7=p[6], command=command,
                             target_system=options.target_system, target_component=options.target_component,
                             source_system=options.source_system, source_component=options.source_component,
                             confirmation=0, from_external=True)


# --- the transport ---------------------------------------------------------------------------


class Px4DdsFlightController(Px4Link):
    """The :class:`~..interfaces.FlightController` of upstream PX4 over uXRCE-DDS.

    Args:
      thrust_map: thrust [N] + battery voltage -> normalised ESC command.
      nr: rotor count (commands with another count are refused, ValueError).
      options: :class:`Px4DdsOptions`.
      clock: stamps receptions and outgoing ``timestamp`` fields (default MonotonicClock).
      input_lock: held while a sample is stamped, decoded and stored (share the joint
        transport's, e.g. ``SilLink.input_lock``, so that a flight sees consistent inputs).
      on_sample: called in the receive thread as ``on_sample(topic_key, cdr_bytes, t_received)``
        for every accepted sample (logging); its exceptions are counted, not raised.

    Counters (:meth:`stats`, :class:`~.px4_link.Px4Link`): rejected by reason ``non_finite``,
    ``frame``, ``decode``, ``no_data`` (a writer's instance-state change) per input.
    """

    SLOTS = px.ActuatorMotors.NUM_CONTROLS

    def __init__(self, thrust_map: ThrustMap, nr: int, options: Px4DdsOptions | None = None, *,
                 clock: Clock | None = None, input_lock: threading.Lock | None = None,
                 on_sample: Callable[[str, bytes, float], None] | None = None):
        from cyclonedds.core import GuardCondition, InstanceState, ReadCondition, SampleState, ViewState, WaitSet

        self.options = options if options is not None else Px4DdsOptions()
        super().__init__(thrust_map, nr, self.options.motor_index, clock=clock, input_lock=input_lock,
                         on_sample=on_sample)
        self.failsafe_reported: bool | None = None
        self._dds = DdsEndpoints(self.options, read=["odometry", "status", "battery"],
                                 write=["offboard_control_mode", "actuator_motors", "vehicle_command"])
        self._stop = GuardCondition(self._dds.participant)
        self._waitset = WaitSet(self._dds.participant)
        mask = SampleState.NotRead | ViewState.Any | InstanceState.Any
        for reader in self._dds.readers.values():
            self._waitset.attach(ReadCondition(reader, mask))
        self._waitset.attach(self._stop)
        self._thread = threading.Thread(target=self._receive_loop, name="px4-dds-receive", daemon=True)
        self._thread.start()

    # -- inputs ------------------------------------------------------------------------------

    def _receive_loop(self) -> None:
        from cyclonedds.sub import InvalidSample
        from cyclonedds.util import duration

        decoders = {"odometry": self._on_odometry, "status": self._on_status, "battery": self._on_battery}
        while not self._closed.is_set():
            self._waitset.wait(duration(milliseconds=200))
            if self._closed.is_set():
                break
            for key, reader in list(self._dds.readers.items()):
                try:
                    samples = reader.take(N=64)
                except Exception:  # noqa: BLE001 - a sample that does not deserialise
                    self._count(self._rejected, f"{key}:decode")
                    continue
                for sample in samples:
                    if isinstance(sample, InvalidSample):  # an instance-state change (a writer left), no data
                        self._count(self._rejected, f"{key}:no_data")
                        continue
                    with self.input_lock:
                        t = self.clock.now()
                        try:
                            decoders[key](sample, t)
                        except Exception:  # noqa: BLE001 - the receive thread must outlive any sample
                            self._count(self._rejected, f"{key}:decode")
                            continue
                    if self.on_sample is not None:
                        self._notify(key, sample.serialize(), t)

    def _on_odometry(self, m: px.VehicleOdometry, t: float) -> None:
        try:
            odom = odometry_from_px4(m, t, self.options.world)
        except ValueError:
            self._count(self._rejected, "odometry:frame")
            self.odometry.reject()
            return
        if not odom.is_finite() and not self.options.accept_non_finite:
            self._count(self._rejected, "odometry:non_finite")
            self.odometry.reject()
            return
        self.odometry.put(odom)
        self._count(self._received, "odometry")

    def _on_status(self, m: px.VehicleStatus, t: float) -> None:
        self.status.put(status_from_px4(m, t))
        self.failsafe_reported = bool(m.failsafe)
        self._count(self._received, "status")

    def _on_battery(self, m: px.BatteryStatus, t: float) -> None:
        self._put_battery(battery_from_px4(m, t))
        self._count(self._received, "battery")

    # -- outputs -----------------------------------------------------------------------------

    def _write(self, key: str, sample) -> None:
        try:
            self._dds.writers[key].write(sample)
            self._count(self._sent, key)
        except Exception:  # noqa: BLE001 - a send never raises into the control loop
            self._count(self._sent, f"{key}:error")

    def _send_motors(self, u: np.ndarray, t: float) -> None:
        self._write("actuator_motors", px.ActuatorMotors(
            timestamp=self._now_us(), timestamp_sample=int(t * 1e6), reversible_flags=0,
            control=self.in_slots(u, float("nan"))))

    def send_proof_of_life(self) -> None:
        self._write("offboard_control_mode", px.OffboardControlMode(timestamp=self._now_us(), direct_actuator=True))

    def arm(self, armed: bool) -> None:
        self._write("vehicle_command", vehicle_command(px.VehicleCommand.VEHICLE_CMD_COMPONENT_ARM_DISARM,
                                                       self.options, self._now_us(), 1.0 if armed else 0.0))

    def request_mode(self, mode: FlightMode) -> None:
        main_mode = requested_main_mode(mode)
        self._write("vehicle_command", vehicle_command(px.VehicleCommand.VEHICLE_CMD_DO_SET_MODE, self.options,
                                                       self._now_us(), 1.0, float(main_mode)))

    # -- bookkeeping -------------------------------------------------------------------------

    def matched(self) -> dict[str, int]:
        """Discovered PX4 endpoints per topic (0: the agent or PX4 is not there yet)."""
        return self._dds.matched()

    def wait_for_px4(self, timeout_s: float = 5.0) -> bool:
        """Block until every topic has matched a peer and a status arrived (or the timeout)."""
        deadline = self.clock.now() + timeout_s
        while self.clock.now() < deadline:
            if min(self.matched().values()) >= 1 and self.status.get() is not None:
                return True
            self._closed.wait(0.02)
        return False

    def _wake(self) -> None:
        self._stop.set(True)

    def _release(self) -> None:
        self._waitset = None
        self._dds.close()
