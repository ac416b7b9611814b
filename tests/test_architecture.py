"""The package reads top-down: a module imports only from its own subpackage or lower layers.

The layers (docs/architecture.md): the foundation (small helpers, linear algebra), dynamics,
costs, problem, solvers, missions, MPC, simulation, and the command line on top. Imports are
read from the source (``import`` statements and deferred ``lazy("...")`` imports alike), so an
arrow back up fails here before it becomes a cycle.
"""

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / "borinot_jax"

LAYERS = {
    "_struct": 0, "_choices": 0, "_validate": 0, "_lazy": 0, "_cpu": 0, "_atomic": 0, "_precision": 0,
    "_scalar_program": 0,  # runs a jaxpr as scalar code over lanes (the GPU rollout kernels)
    "_distributed": 0, "_supervisor": 0,  # jax.distributed helpers; a child process whose end is reported
    "linalg": 0.5,  # the foundation's linear algebra asks _cpu what it is traced for
    "dynamics": 1,
    "costs": 2, "analysis": 2,
    "problem": 3, "plots": 3,
    "solvers": 4,
    "trajectory": 5,
    "missions": 6,
    "mpc": 7, "studies": 7,  # design studies and the MPC: neither imports the other
    "replay": 7,  # 3D replays of trajectory files, with the mission's targets
    "sim": 8,
    "cli": 9,
}


def _imports(file: Path):
    """(line, imported borinot_jax module) pairs of one source file."""
    parts = list(file.relative_to(PACKAGE.parent).with_suffix("").parts)
    package = parts[:-1]  # the package a relative import starts from (also for __init__.py)
    for node in ast.walk(ast.parse(file.read_text())):
        if isinstance(node, ast.ImportFrom):
            base = package[: len(package) - node.level + 1] if node.level else []
            target = ".".join(base + ([node.module] if node.module else [])) if node.level else (node.module or "")
            names = [target] if node.module else [f"{target}.{a.name}" for a in node.names]
            yield from ((node.lineno, n) for n in names if n.startswith("borinot_jax"))
        elif isinstance(node, ast.Import):
            yield from ((node.lineno, a.name) for a in node.names if a.name.startswith("borinot_jax"))
        elif (isinstance(node, ast.Call) and getattr(node.func, "id", None) == "lazy" and node.args
              and isinstance(node.args[0], ast.Constant) and str(node.args[0].value).startswith("borinot_jax")):
            yield node.lineno, node.args[0].value


def _top(module: str) -> str | None:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else None


FILES = sorted(PACKAGE.rglob("*.py"))


def test_every_subpackage_has_a_layer():
    tops = {_top(".".join(f.relative_to(PACKAGE.parent).with_suffix("").parts)) for f in FILES} - {None, "__init__"}
    assert tops <= set(LAYERS), f"add to LAYERS (and docs/architecture.md): {sorted(tops - set(LAYERS))}"


@pytest.mark.parametrize("file", FILES, ids=[str(f.relative_to(PACKAGE)) for f in FILES])
def test_no_import_points_up(file):
    here = _top(".".join(file.relative_to(PACKAGE.parent).with_suffix("").parts))
    if here in (None, "__init__"):
        return  # the package's own __init__ may re-export anything
    for line, target in _imports(file):
        there = _top(target)
        if there is None or there == here:
            continue
        assert LAYERS[there] < LAYERS[here], f"{file.relative_to(PACKAGE)}:{line} imports {target} (layer {there} is not below {here})"


RUNTIME = PACKAGE.parent / "runtime" / "borinot_runtime"


@pytest.mark.parametrize("file", FILES, ids=[str(f.relative_to(PACKAGE)) for f in FILES])
def test_the_library_never_imports_the_runtime_except_the_command_line(file):
    if file.name == "cli.py" and file.parent == PACKAGE:
        return
    for node in ast.walk(ast.parse(file.read_text())):
        names = ([node.module or ""] if isinstance(node, ast.ImportFrom) else
                 [a.name for a in node.names] if isinstance(node, ast.Import) else [])
        assert not any(n.startswith("borinot_runtime") for n in names), f"{file.relative_to(PACKAGE)} imports the runtime"


_NO_JAX = ("supervisor.py", "odometry_gate.py", "scheduler.py", "realtime.py", "clock.py", "interfaces.py", "log.py",
           "sim_vehicle.py", "sim_vehicle_model.py", "thrust_map.py", "frames.py", "transports/px4_dds.py",
           "transports/px4_types.py", "transports/px4_modes.py", "transports/px4_link.py", "transports/px4_mavlink.py",
           "fakes/px4_dds_peer.py", "fakes/px4_mavlink_peer.py", "transports/odri_protocol.py",
           "transports/odri_ethernet.py", "fakes/odri_board.py", "transports/px4_fork.py", "fakes/px4_fork_peer.py",
           "dry_run.py", "transports/udp.py")


@pytest.mark.parametrize("name", _NO_JAX)
def test_runtime_logic_modules_import_no_jax_at_module_level(name):
    """The supervisor, the log tools and the simulated vehicle start without JAX."""
    tree = ast.parse((RUNTIME / name).read_text())
    for node in tree.body:  # module level only: a deferred import inside a function is fine
        names = ([node.module or ""] if isinstance(node, ast.ImportFrom) else
                 [a.name for a in node.names] if isinstance(node, ast.Import) else [])
        assert not any(n == "jax" or n.startswith("jax.") for n in names), f"{name} imports {names}"
