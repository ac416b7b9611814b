"""Real-time MPC: Rail / Weighted / Carrot controllers and the 400 Hz tracking controller."""

from .controllers import KINDS, MPC, MPCConfig, MPCOutput, MPCParams, MPCState, MPCStats, carrot_mpc, mpc_step, rail_mpc, weighted_mpc
from .reference import Reference, control_at, hover_hold, resample, shift_plan, state_at
from .tracking import MODES, tracking_control

__all__ = [
    "KINDS", "MODES", "MPC", "MPCConfig", "MPCOutput", "MPCParams", "MPCState", "MPCStats", "Reference", "carrot_mpc",
    "control_at", "hover_hold", "mpc_step", "rail_mpc", "resample", "shift_plan", "state_at", "tracking_control", "weighted_mpc",
]
