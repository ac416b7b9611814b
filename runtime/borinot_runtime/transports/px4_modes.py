"""PX4's mode and command numbers, shared by its DDS and MAVLink links (no dependencies).

Sources: ``px4_custom_mode.h`` (custom main modes, what DO_SET_MODE's param2 and the HEARTBEAT's
``custom_mode >> 16`` carry), MAVLink's common dialect (command ids), runtime_interfaces.md §1.
"""

from __future__ import annotations

from ..interfaces import FlightMode

#: PX4 custom main modes (``px4_custom_mode.h``)
PX4_CUSTOM_MAIN_MODE = {"manual": 1, "altctl": 2, "position": 3, "auto": 4, "acro": 5, "offboard": 6,
                        "stabilized": 7}
#: our mode requests as PX4 custom main modes (DO_SET_MODE param2, with param1 = 1: custom mode)
MODE_REQUEST = {FlightMode.MANUAL: PX4_CUSTOM_MAIN_MODE["manual"],
                FlightMode.POSITION: PX4_CUSTOM_MAIN_MODE["position"],
                FlightMode.OFFBOARD: PX4_CUSTOM_MAIN_MODE["offboard"]}
#: PX4 custom main modes as our modes (any other: FlightMode.OTHER)
MAIN_MODE_FLIGHT_MODE = {code: mode for mode, code in MODE_REQUEST.items()}

CMD_DO_SET_MODE = 176
CMD_COMPONENT_ARM_DISARM = 400


def requested_main_mode(mode: FlightMode) -> int:
    """PX4's custom main mode for a request; ValueError for a mode that cannot be requested."""
    if mode not in MODE_REQUEST:
        raise ValueError(f"mode {mode!r} cannot be requested")
    return MODE_REQUEST[mode]
