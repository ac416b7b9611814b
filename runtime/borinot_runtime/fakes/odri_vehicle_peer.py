"""The SIL vehicle's joints behind a fake ODRI master board (raw Ethernet, a veth end).

:class:`FakeMasterBoard` runs the board's protocol (handshake, 1 kHz sensor packets, the 20 ms
control timeout); instead of its rotor model, the "motors" are the simulated limb: a command
packet's references (motor side) become the vehicle's joint command through the limb's
conversions (:class:`~..transports.odri_ethernet.LimbConfig`, the inverse of the driver's), and
the vehicle's joint state becomes the motors' positions, velocities and currents in the next
sensor packet. Motors enabled in the command enable the joints; a disabled command, or the
board's timeout (zero commands, limp), disables them.

``poll`` / ``publish`` as the flight-controller fakes (:mod:`.px4_dds_peer`), for the joint
messages.
"""

from __future__ import annotations

import numpy as np

from ..transports import odri_protocol as op
from ..transports import sil_protocol as sp
from ..transports.odri_ethernet import LimbConfig
from .odri_board import FakeMasterBoard


class _Limb:
    """The board's motor model: the simulated joints, through the limb's conversions."""

    def __init__(self, limb: LimbConfig):
        self.limb = limb
        self.state: sp.JointStateMsg | None = None
        self.out: list[sp.Message] = []
        self.enabled = False

    def step(self, command: op.Command | None, enabled: np.ndarray, dt: float):
        motors = [(0.0, 0.0, 0.0)] * 12
        joints_enabled = command is not None and all(enabled[m] for m in self.limb.motor_numbers)
        if joints_enabled != self.enabled:
            self.enabled = joints_enabled
            self.out.append(sp.JointEnableMsg(joints_enabled))
        if joints_enabled:
            m = [command.motors[k] for k in self.limb.motor_numbers]
            c = self.limb.joint_command([x.position_rad for x in m], [x.velocity_radps for x in m],
                                        [x.current_a for x in m], [x.kp for x in m], [x.kd for x in m])
            self.out.append(sp.JointCommandMsg(c.torque_nm, c.position_ref_rad, c.velocity_ref_radps, c.kp, c.kd))
        if self.state is not None:
            theta, omega, current = self.limb.motor_sensors(self.state.position_rad, self.state.velocity_radps,
                                                            self.state.torque_nm)
            for j, k in enumerate(self.limb.motor_numbers):
                motors[k] = (float(theta[j]), float(omega[j]), float(current[j]))
        return motors


class FakeOdriJoints:
    """The vehicle's joint side as a master board on ``iface`` (protocol ``version``)."""

    JOINT_MESSAGES = (sp.JointStateMsg,)

    def __init__(self, iface: str, version: int = 3, limb: LimbConfig | None = None,
                 control_timeout_s: float = 0.020):
        self.limb = limb if limb is not None else LimbConfig()
        self._model = _Limb(self.limb)
        spi = 0
        for m in self.limb.motor_numbers:
            spi |= 1 << (m // 2)
        self.board = FakeMasterBoard(iface, version, spi_connected=spi, motors=self._model,
                                     control_timeout_s=control_timeout_s)
        self._t_tick = None

    def poll(self, t: float) -> list[sp.Message]:
        self.board.tick(t, 0.001 if self._t_tick is None else max(t - self._t_tick, 0.0))
        self._t_tick = t
        out, self._model.out = self._model.out, []
        return out

    def publish(self, msg: sp.Message, t: float) -> bool:
        if isinstance(msg, sp.JointStateMsg):
            self._model.state = msg
            return True
        return False

    def stats(self) -> dict:
        return self.board.stats()

    def close(self) -> None:
        self.board._sock.close()
