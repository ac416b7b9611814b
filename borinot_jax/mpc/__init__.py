"""Real-time MPC: Rail / Weighted / Carrot / task-in-the-loop controllers and the 400 Hz tracking controller.

- :mod:`.tick`: the shared tick (warm start, fixed iterations, finiteness check, fallback),
  :class:`MPC` (init / compile / step), :class:`MPCConfig`, :class:`ControllerKind`;
- :mod:`.rail`, :mod:`.weighted`, :mod:`.carrot`, :mod:`.task`: one controller each, with its
  own traced params (:class:`RailParams`, :class:`WeightedParams`, :class:`CarrotParams`,
  :class:`TaskParams`, all :class:`MPCParams`), per-node cost data and constructor;
- :mod:`.reference`: the offline trajectory sampled on the manifold at any time;
- :mod:`.tracking`: the controller that runs between MPC ticks.
"""

from .carrot import CarrotParams, carrot_mpc
from .rail import RAIL_CONTROL_WEIGHT, RAIL_STATE_GROUP_WEIGHTS, RailParams, rail_mpc, rail_state_weights
from .reference import Reference, control_at, hover_hold, resample, shift_plan, state_at
from .task import TASK_TRACK_GROUPS, TaskParams, task_mpc
from .tick import (
    KINDS,
    MPC,
    ControllerKind,
    MPCConfig,
    MPCOutput,
    MPCParams,
    MPCState,
    MPCStats,
    StageSchedule,
    mpc_step,
)
from .tracking import MODES, tracking_control
from .weighted import WeightedParams, weighted_mpc

__all__ = [
    "KINDS", "MODES", "MPC", "RAIL_CONTROL_WEIGHT", "RAIL_STATE_GROUP_WEIGHTS", "CarrotParams", "ControllerKind",
    "MPCConfig", "MPCOutput", "MPCParams", "MPCState", "MPCStats", "RailParams", "Reference", "StageSchedule",
    "TASK_TRACK_GROUPS", "TaskParams", "WeightedParams", "carrot_mpc", "control_at", "hover_hold", "mpc_step", "rail_mpc", "rail_state_weights", "resample", "shift_plan",
    "state_at", "task_mpc", "tracking_control", "weighted_mpc",
]
