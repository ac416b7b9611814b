"""The simulated vehicle's logic: a MuJoCo plant behind a PX4-like flight controller and an
ODRI-like joint driver, one :meth:`SimVehicle.tick` per 1 kHz plant step.

No sockets, no clock of its own (times are passed in) and no JAX: :mod:`.sim_vehicle` runs it
in real time behind the SIL UDP protocol, tests step it by hand. The behaviour it emulates is
tabulated in :mod:`.sim_vehicle`.
"""

from __future__ import annotations

import collections
import dataclasses
import json
import math

import mujoco
import numpy as np

# The simulator's submodules only (borinot_jax.sim and the description import no JAX).
from borinot_jax.sim.plant import Disturbance, MujocoPlant, PlantOptions

from ._position_hold import PositionHold, PositionHoldGains, cross, quat_to_rot, yaw_of
from .interfaces import FlightMode
from .transports import sil_protocol as sp


@dataclasses.dataclass(frozen=True)
class SimVehicleOptions:
    """Settings of the simulated vehicle (see the module docstring for the behaviour).

    Attributes:
      plant: the MuJoCo plant's options; the loop runs at ``1 / plant.timestep_s`` (1 kHz).
        ``delay_s`` and ``noise_std`` apply to the published measurements.
      odometry_rate_hz, joint_state_rate_hz, status_rate_hz, battery_rate_hz: publication
        rates, rounded to a whole number of loop ticks.
      initial_mode: ``"manual"``, ``"position"`` or ``"offboard"``.
      odometry_dropouts, joint_state_dropouts: ``(start_s, duration_s)`` intervals without
        that stream. nan_odometry_at_s: the first odometry sample at or after each time is
        NaN. wild_odometry_at_s: ``(t_s, dx, dy, dz)``: the first sample at or after t_s
        has its position offset by (dx, dy, dz) [m].
      fault_time_origin: what the fault times above count from: ``"start"`` (the vehicle's
        first tick) or ``"armed"`` (its first arming; no fault before it). A test of the
        runtime's reaction in flight uses ``"armed"``: how long the runtime takes to start
        (seconds on a loaded machine) must not move the fault before the take-off.
      max_catchup_s: further behind than this, the loop skips ticks (counted) instead of
        running them back to back; the simulation then lags the wall clock.
      spin_s: busy-wait before each deadline (:class:`MonotonicClock`).
    """

    plant: PlantOptions = PlantOptions()
    odometry_rate_hz: float = 250.0
    joint_state_rate_hz: float = 1000.0
    status_rate_hz: float = 10.0
    battery_rate_hz: float = 5.0
    initial_mode: str = "position"
    hold_until_armed: bool = True
    ground_z_m: float | None = 0.0
    offboard_entry_window_s: float | None = 1.0
    offboard_loss_timeout_s: float | None = None
    joint_command_timeout_s: float | None = None
    safe_joint_kp: float = 2.0
    safe_joint_kd: float = 0.1
    position_hold: PositionHoldGains = PositionHoldGains()
    odometry_dropouts: tuple[tuple[float, float], ...] = ()
    joint_state_dropouts: tuple[tuple[float, float], ...] = ()
    nan_odometry_at_s: tuple[float, ...] = ()
    wild_odometry_at_s: tuple[tuple[float, float, float, float], ...] = ()
    fault_time_origin: str = "start"
    max_catchup_s: float = 0.02
    spin_s: float = 3e-4

    def __post_init__(self):
        FlightMode(self.initial_mode)
        if self.fault_time_origin not in ("start", "armed"):
            raise ValueError(f"SimVehicleOptions.fault_time_origin: expected 'start' or 'armed', "
                             f"got {self.fault_time_origin!r}")
        for name in ("odometry_rate_hz", "joint_state_rate_hz", "status_rate_hz", "battery_rate_hz"):
            if not getattr(self, name) > 0:
                raise ValueError(f"SimVehicleOptions.{name}: expected a rate > 0, got {getattr(self, name)!r}")

    def to_json(self) -> str:
        return json.dumps(dataclasses.asdict(self))

    @classmethod
    def from_json(cls, text: str) -> SimVehicleOptions:
        d = json.loads(text)
        p = d.pop("plant", {})
        p["disturbances"] = tuple(Disturbance(**{k: tuple(v) if isinstance(v, list) else v for k, v in x.items()})
                                  for x in p.get("disturbances", ()))
        gains = PositionHoldGains(**d.pop("position_hold", {}))
        for key in ("odometry_dropouts", "joint_state_dropouts", "wild_odometry_at_s"):
            d[key] = tuple(tuple(x) for x in d.get(key, ()))
        d["nan_odometry_at_s"] = tuple(d.get("nan_odometry_at_s", ()))
        return cls(plant=PlantOptions(**p), position_hold=gains, **d)


def default_x0(desc, height_m: float = 1.0) -> np.ndarray:
    """Level at rest at ``(0, 0, height_m)``, joints at zero."""
    nj = desc.pin_model.nv - 6
    x0 = np.zeros(13 + 2 * nj)
    x0[2], x0[6] = height_m, 1.0
    return x0


class SimVehicle:
    """The vehicle's logic, one :meth:`tick` per plant step; no sockets and no clock of its
    own (``t`` is passed in), so it is testable with made-up times."""

    def __init__(self, desc, x0, options: SimVehicleOptions = SimVehicleOptions()):
        self.options = o = options
        self.plant = MujocoPlant(desc, x0, dataclasses.replace(o.plant, noise_std=None, delay_s=0.0))
        self.nr, self.nj = self.plant.nr, self.plant.nj
        self.dt = o.plant.timestep_s
        self.x0 = np.asarray(x0, float)
        self.power = desc.power_model
        self._qpos0 = self.plant.data.qpos[:7].copy()
        self._rng = np.random.default_rng(o.plant.seed)
        std = o.plant.noise_std or {}
        self._noise = [float(std.get(g, 0.0)) for g in ("position_m", "attitude_rad", "joints_rad",
                                                        "linear_velocity_mps", "angular_velocity_radps",
                                                        "joint_velocities_radps")]
        n_delay = int(round(o.plant.delay_s / self.dt))
        self._history = collections.deque(maxlen=n_delay + 1)
        self._delay = n_delay * self.dt
        lo, hi = desc.control_bounds()
        import pinocchio as pin

        model = self.plant.model
        self._hold = PositionHold(desc.allocation_matrix(), pin.computeTotalMass(desc.pin_model),
                                  model.body_inertia[self.plant.base], (lo[: self.nr], hi[: self.nr]),
                                  gravity_mps2=float(np.linalg.norm(model.opt.gravity)), gains=o.position_hold)
        self.armed = False
        self.mode = FlightMode(o.initial_mode)
        self.failsafe = False
        self.held = o.hold_until_armed
        self.thrust_cmd = np.zeros(self.nr)
        self.t_proof_of_life = -math.inf
        self.joints_enabled = False
        self.joint_cmd: sp.JointCommandMsg | None = None
        self.t_joint_cmd = -math.inf
        self._setpoint = None
        self._status_due = True
        self.u = np.zeros(self.nr + self.nj)
        self.counts = collections.Counter()
        self._period = {name: max(1, round(1.0 / (rate * self.dt))) for name, rate in (
            ("odometry", o.odometry_rate_hz), ("joint_state", o.joint_state_rate_hz),
            ("status", o.status_rate_hz), ("battery", o.battery_rate_hz))}
        self._nan_at = sorted(o.nan_odometry_at_s)
        self._wild_at = sorted(o.wild_odometry_at_s)
        self._k = 0
        self.t_first_armed: float | None = None
        self._x = self.state()
        self._history.append(self._x)

    def state(self) -> np.ndarray:
        """The true state, our layout (``MujocoPlant.state`` in ~3 us instead of ~50 us)."""
        mj, d, nj = mujoco, self.plant.data, self.nj
        q = d.qpos[3:7] / np.linalg.norm(d.qpos[3:7])
        neg, v = np.empty(4), np.empty(3)
        mj.mju_negQuat(neg, q)
        mj.mju_rotVecQuat(v, d.qvel[:3], neg)
        x = np.empty(13 + 2 * nj)
        x[:3], x[3:6], x[6], x[7 : 7 + nj] = d.qpos[:3], q[1:], q[0], d.qpos[7 : 7 + nj]
        x[7 + nj : 10 + nj], x[10 + nj : 13 + nj], x[13 + nj :] = v, d.qvel[3:6], d.qvel[6 : 6 + nj]
        return x

    # --- commands --------------------------------------------------------------------------

    def handle(self, msg: sp.Message, t: float) -> None:
        """Apply one received command at vehicle time ``t``."""
        self.counts[type(msg).__name__] += 1
        if isinstance(msg, sp.RotorThrustsMsg):
            if msg.is_finite():
                self.thrust_cmd = msg.thrust_n
            else:
                self.counts["non_finite_thrusts"] += 1
        elif isinstance(msg, sp.ProofOfLifeMsg):
            self.t_proof_of_life = t
        elif isinstance(msg, sp.ArmMsg):
            if msg.armed and self.t_first_armed is None:
                self.t_first_armed = t
            if msg.armed != self.armed:
                self.armed, self._setpoint, self._status_due = msg.armed, None, True
                self.held = self.held and not msg.armed
        elif isinstance(msg, sp.ModeMsg):
            self._request_mode(msg.mode, t)
        elif isinstance(msg, sp.JointEnableMsg):
            if msg.enabled and not self.joints_enabled:
                q = self._x[7 : 7 + self.nj]
                z = np.zeros(self.nj)
                self.joint_cmd = sp.JointCommandMsg(z, q, z, np.full(self.nj, self.options.safe_joint_kp),
                                                    np.full(self.nj, self.options.safe_joint_kd))
                self.t_joint_cmd = math.inf  # the hold does not time out
            self.joints_enabled = msg.enabled
        elif isinstance(msg, sp.JointCommandMsg):
            if not msg.is_finite():
                self.counts["non_finite_joint_commands"] += 1
            elif self.joints_enabled:
                self.joint_cmd, self.t_joint_cmd = msg, t

    def _request_mode(self, mode: FlightMode, t: float) -> None:
        window = self.options.offboard_entry_window_s
        if mode == FlightMode.OFFBOARD and window is not None and t - self.t_proof_of_life > window:
            self.counts["offboard_refused"] += 1
        elif mode != self.mode:
            self.mode, self._setpoint = mode, None
            self.failsafe = self.failsafe and mode != FlightMode.OFFBOARD
        self._status_due = True

    # --- one step --------------------------------------------------------------------------

    def _rotor_thrusts(self, x: np.ndarray, t: float) -> np.ndarray:
        timeout = self.options.offboard_loss_timeout_s
        if self.mode == FlightMode.OFFBOARD and timeout is not None and t - self.t_proof_of_life > timeout:
            self.mode, self.failsafe, self._setpoint, self._status_due = FlightMode.POSITION, True, None, True
            self.counts["offboard_loss"] += 1
        if not self.armed or self.mode == FlightMode.MANUAL:
            return np.zeros(self.nr)
        if self.mode == FlightMode.OFFBOARD:
            return self.thrust_cmd
        if self._setpoint is None:
            self._setpoint = (x[:3].copy(), yaw_of(quat_to_rot(x[3:7])))
        data, base = self.plant.data, self.plant.base
        com_base = quat_to_rot(x[3:7]).T @ (data.subtree_com[base] - x[:3])
        return self._hold.thrusts(x, self.nj, com_base, self._setpoint)

    def _joint_torques(self, x: np.ndarray, t: float) -> np.ndarray:
        c = self.joint_cmd
        if not self.joints_enabled or c is None:
            return np.zeros(self.nj)
        timeout = self.options.joint_command_timeout_s
        if timeout is not None and t - self.t_joint_cmd > timeout:
            self.counts["joint_command_loss"] += int(self.t_joint_cmd > -math.inf)
            self.joint_cmd, self.t_joint_cmd = None, -math.inf
            return np.zeros(self.nj)
        nj = self.nj
        q, dq = x[7 : 7 + nj], x[13 + nj :]
        return c.torque_nm + c.kp * (c.position_ref_rad - q) + c.kd * (c.velocity_ref_radps - dq)

    def _constrain(self) -> None:
        qpos, qvel = self.plant.data.qpos, self.plant.data.qvel
        if self.held:
            qpos[:7] = self._qpos0
            qvel[:6] = 0.0
        ground = self.options.ground_z_m
        if ground is not None and qpos[2] < ground:
            qpos[2] = ground
            qvel[:6] = 0.0

    def tick(self, t: float, t_since_start: float) -> list[sp.Message]:
        """Step the plant once with the current commands; return the messages due.
        ``t_since_start``: seconds since the vehicle's first tick (the fault clock of
        ``fault_time_origin="start"``)."""
        if self.options.fault_time_origin == "start":
            t_rel = t_since_start
        else:
            t_rel = -math.inf if self.t_first_armed is None else t - self.t_first_armed
        x = self._x
        u = np.concatenate([self._rotor_thrusts(x, t), self._joint_torques(x, t)])
        self.u = self.plant.step(u)
        self._constrain()
        self._x = self.state()
        self._history.append(self._x)
        out = self._publish(t, t_rel)
        self._k += 1
        return out

    # --- measurements ----------------------------------------------------------------------

    def measurement(self) -> np.ndarray:
        """The published state estimate: delayed by ``plant.delay_s``, with ``noise_std``."""
        x = self._history[0].copy()
        if not any(self._noise):
            return x
        nj, n, r = self.nj, self._noise, self._rng
        x[:3] += n[0] * r.normal(size=3)
        dtheta = n[1] * r.normal(size=3)
        angle = np.linalg.norm(dtheta)
        if angle > 0:
            dq = np.concatenate([np.sin(angle / 2) * dtheta / angle, [np.cos(angle / 2)]])
            x[3:7] = _quat_mul(x[3:7], dq)
        x[7 : 7 + nj] += n[2] * r.normal(size=nj)
        x[7 + nj : 10 + nj] += n[3] * r.normal(size=3)
        x[10 + nj : 13 + nj] += n[4] * r.normal(size=3)
        x[13 + nj :] += n[5] * r.normal(size=nj)
        return x

    def _due(self, name: str) -> bool:
        return self._k % self._period[name] == 0

    def _publish(self, t: float, t_rel: float) -> list[sp.Message]:
        o, nj, out = self.options, self.nj, []
        if self._due("odometry") or self._due("joint_state"):
            x, t_sample = self.measurement(), t - self._delay
        if self._due("odometry") and not any(s <= t_rel < s + d for s, d in o.odometry_dropouts):
            p = x[:3]
            if self._wild_at and t_rel >= self._wild_at[0][0]:
                p = p + np.asarray(self._wild_at.pop(0)[1:])
                self.counts["wild_odometry"] += 1
            odo = sp.OdometryMsg(t_sample, p, x[3:7], x[7 + nj : 10 + nj], x[10 + nj : 13 + nj])
            if self._nan_at and t_rel >= self._nan_at[0]:
                self._nan_at.pop(0)
                nan = np.full(3, np.nan)
                odo = sp.OdometryMsg(t_sample, nan, np.full(4, np.nan), nan, nan)
                self.counts["nan_odometry"] += 1
            out.append(odo)
        if self._due("joint_state") and not any(s <= t_rel < s + d for s, d in o.joint_state_dropouts):
            out.append(sp.JointStateMsg(t_sample, x[7 : 7 + nj], x[13 + nj :], self.u[self.nr :], 0,
                                        self.joints_enabled))
        if self._due("status") or self._status_due:
            out.append(sp.StatusMsg(self.armed, self.mode, self.failsafe))
            self._status_due = False
        if self._due("battery"):
            out.append(self._battery())
        return out

    def _battery(self) -> sp.BatteryMsg:
        pm = self.power
        if pm is None:
            return sp.BatteryMsg(25.2, math.nan, math.nan)
        current = float(np.sum(pm.rotor_current(self.u[: self.nr])))
        if pm.has_joint_actuator:
            current += float(np.sum(np.abs(self.u[self.nr :]))) / (pm.motor_constant_nm_per_a * pm.gear_ratio)
        return sp.BatteryMsg(pm.battery_voltage_v, current, math.nan)


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of quaternions (x, y, z, w)."""
    av, aw, bv, bw = a[:3], a[3], b[:3], b[3]
    return np.concatenate([aw * bv + bw * av + cross(av, bv), [aw * bw - av @ bv]])
