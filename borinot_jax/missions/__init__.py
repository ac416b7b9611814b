"""Missions: staged YAML files -> validated specs -> padded optimal-control problems.

    spec = load_mission("sagittal_2.0")          # bundled name or a path; validated, no JAX
    mission = compile_mission(spec)              # Problem + cold start + metadata
    sol = solvers.solve(mission.problem, make_solver(spec),      # the file's solver block
                        mission.xs_init, mission.us_init)            # the file's initial_guess
    xs, us = mission.trim(sol.xs, sol.us)
"""

from __future__ import annotations

from pathlib import Path

from .._lazy import lazy_exports
from .._validate import ConfigError, bundled_yaml_files, did_you_mean, resolve_file
from .schema import MissionSpec, StageSpec, TermSpec, load_mission_file

LIBRARY = Path(__file__).parent / "library"


def bundled_missions() -> dict[str, Path]:
    """Names and files of the missions shipped in ``borinot_jax/missions/library``."""
    return bundled_yaml_files(LIBRARY)


def load_mission(mission: str | Path) -> MissionSpec:
    """A bundled mission by name, or a mission file by path (validated)."""
    bundled = bundled_missions()
    file = resolve_file(mission, bundled)
    if file is not None:
        return load_mission_file(file)
    raise ConfigError(None, "mission", f"no bundled mission or file named {str(mission)!r}"
                                       f"{did_you_mean(str(mission), bundled)}; bundled: {', '.join(bundled)}")


__all__ = [
    "DEFAULT_BUCKET", "CompiledMission", "MissionSpec", "StageSpec", "TermSpec", "bundled_missions",
    "compile_for_store", "compile_mission", "load_mission", "load_mission_file", "make_solver", "mission_slots",
    "program_max_iter", "union_slots",
]


# The compiler (JAX) is imported on first use: listing and validating missions need no JAX.
__getattr__, __dir__ = lazy_exports(__name__, {name: "compile" for name in (
    "DEFAULT_BUCKET", "CompiledMission", "compile_for_store", "compile_mission", "make_solver", "mission_slots",
    "program_max_iter", "union_slots")})
