"""Check, in the runtime-only venv, what the README's first command must leave and import.

Run by .ci/run right after that command, from the repository root. Fails (exit 1) unless:
- the test extra is absent (so this really is the dependency set a newcomer gets);
- every module of borinot_jax imports;
- the trajectory the command names (``<mission>.npz``) holds finite ``xs`` (N+1, nx) and
  ``us`` (N, nu), the ``--plot`` folder holds the five figures as PNG files, and the
  ``--view`` page (when the command has one) is a self-contained 3D replay.
It prints the versions that were resolved, for the CI log and README's "tested together".
"""

import importlib
import importlib.metadata as metadata
import pkgutil
import shlex
import subprocess
import sys
from pathlib import Path

FIGURES = ("base_pose", "angular_velocity_and_torque", "joints", "thrusts", "power_energy")
REPORTED = ("jax", "jaxlib", "numpy", "pin", "example-robot-data", "mujoco", "mujoco-mjx", "pyyaml", "matplotlib")
TEST_ONLY = ("crocoddyl", "pytest", "hypothesis")


def fail(message: str) -> None:
    print(f"check_main_job: FAIL: {message}", file=sys.stderr)
    raise SystemExit(1)


def main() -> None:
    command = subprocess.run(
        [sys.executable, ".ci/readme_commands.py", "main"], check=True, capture_output=True, text=True
    ).stdout.strip()
    words = shlex.split(command.split("&&")[-1])
    if words[:2] != ["borinot", "solve"]:
        fail(f"the README's main job is not a 'borinot solve': {command!r}")
    mission = words[2]
    plot_dir = Path(words[words.index("--plot") + 1]) if "--plot" in words else None
    out = Path(words[words.index("--out") + 1]) if "--out" in words else Path(f"{_mission_name(mission)}.npz")
    view = Path(words[words.index("--view") + 1]) if "--view" in words else None

    print("runtime set:", ", ".join(f"{p} {metadata.version(p)}" for p in REPORTED))
    present = [p for p in TEST_ONLY if _installed(p)]
    if present:
        fail(f"the runtime venv has test-extra packages: {present}")

    import borinot_jax

    names = [m.name for m in pkgutil.walk_packages(borinot_jax.__path__, "borinot_jax.")]
    for name in names:
        importlib.import_module(name)
    print(f"imported all {len(names)} borinot_jax modules")

    import numpy as np

    if not out.is_file():
        fail(f"{out} was not written")
    with np.load(out, allow_pickle=False) as data:
        xs, us = data["xs"], data["us"]
    if xs.ndim != 2 or us.ndim != 2 or xs.shape[0] != us.shape[0] + 1 or not (np.isfinite(xs).all() and np.isfinite(us).all()):
        fail(f"{out}: expected finite xs (N+1, nx) and us (N, nu), got {xs.shape}, {us.shape}")
    print(f"{out}: xs {xs.shape}, us {us.shape}")
    if plot_dir is not None:
        for name in FIGURES:
            png = plot_dir / f"{name}.png"
            if not png.is_file() or png.read_bytes()[:8] != b"\x89PNG\r\n\x1a\n" or png.stat().st_size < 10_000:
                fail(f"{png} is missing or not a PNG figure")
        print(f"{plot_dir}: {', '.join(FIGURES)}")
    if view is not None:  # the 3D replay page: meshcat's viewer and the replay's title, inline
        html = view.read_text() if view.is_file() else ""
        if "new MeshCat.Viewer" not in html or 'id="borinot-title"' not in html or "<script src=" in html:
            fail(f"{view} is missing or not a self-contained replay page")
        print(f"{view}: {len(html) / 1e6:.1f} MB replay page")


def _mission_name(mission: str) -> str:
    """The CLI's default output name: a bundled mission's name, or a file's stem."""
    return Path(mission).stem if mission.endswith((".yaml", ".yml")) else mission


def _installed(name: str) -> bool:
    try:
        metadata.version(name)
        return True
    except metadata.PackageNotFoundError:
        return False


if __name__ == "__main__":
    main()
