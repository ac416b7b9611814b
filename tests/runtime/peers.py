"""Test helpers: a fake flight controller served by a thread, with a vehicle that obeys."""

import math
import threading
import time

import numpy as np
from borinot_runtime.interfaces import FlightMode
from borinot_runtime.transports import sil_protocol as sp

YAW_90 = np.array([0.0, 0.0, np.sin(np.pi / 4), np.cos(np.pi / 4)])


class MiniVehicle:
    """The fake PX4 served at 1 kHz by a thread, with a vehicle that obeys arm and mode
    messages and reports a fixed pose (enough for the link; flights use the SIL vehicle)."""

    def __init__(self, fake):
        self.fake, self.armed, self.mode, self.got = fake, False, FlightMode.POSITION, []
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self.run, daemon=True)
        self.thread.start()

    def run(self):
        while not self.stop.is_set():
            t = time.monotonic()
            for msg in self.fake.poll(t):
                self.got.append(msg)
                if isinstance(msg, sp.ArmMsg):
                    self.armed = msg.armed
                elif isinstance(msg, sp.ModeMsg):
                    self.mode = msg.mode
            self.fake.publish(sp.StatusMsg(self.armed, self.mode), t)
            self.fake.publish(sp.OdometryMsg(t, np.array([1.0, 2.0, 3.0]), YAW_90, np.zeros(3), np.zeros(3)), t)
            self.fake.publish(sp.BatteryMsg(23.0, 10.0, math.nan), t)
            time.sleep(0.001)

    def close(self):
        self.stop.set()
        self.thread.join(2.0)
        self.fake.close()


def wait_for(predicate, timeout_s=3.0):
    """Poll ``predicate`` every 5 ms until true (True) or ``timeout_s`` (False)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.005)
    return False
