"""Test helpers: random states, controls and random kinematic trees."""

import numpy as np
import pinocchio as pin


def random_states(pin_model: pin.Model, n: int, seed: int, vel_scale: float = 1.0) -> np.ndarray:
    """n random states [q, v]: joints within +-1 rad, base anywhere, random velocities."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        q = pin.randomConfiguration(pin_model, -np.ones(pin_model.nq), np.ones(pin_model.nq))
        q[:3] = rng.normal(size=3)
        out.append(np.concatenate([q, vel_scale * rng.normal(size=pin_model.nv)]))
    return np.array(out)


def random_controls(nr: int, nj: int, n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.concatenate([rng.uniform(0.0, 10.0, (n, nr)), rng.normal(size=(n, nj))], axis=1)


def random_tree_model(n_joints: int = 7, seed: int = 0) -> pin.Model:
    """A random free-flyer tree with branching and every supported joint type.

    Joints cycle through RX, RY, RZ, revolute-unaligned, PX, PY, PZ, prismatic-unaligned;
    each attaches to a random earlier body, with random placements and inertias, and carries
    an extra operational frame at a random offset.
    """
    rng = np.random.default_rng(seed)
    pin.seed(seed)
    model = pin.Model()
    base = model.addJoint(0, pin.JointModelFreeFlyer(), pin.SE3.Identity(), "root_joint")
    model.appendBodyToJoint(base, pin.Inertia.Random(), pin.SE3.Identity())
    model.addBodyFrame("base_link", base, pin.SE3.Identity(), model.addJointFrame(base, -1))

    def unit(v):
        return v / np.linalg.norm(v)

    makers = [
        pin.JointModelRX, pin.JointModelRY, pin.JointModelRZ,
        lambda: pin.JointModelRevoluteUnaligned(unit(rng.normal(size=3))),
        pin.JointModelPX, pin.JointModelPY, pin.JointModelPZ,
        lambda: pin.JointModelPrismaticUnaligned(unit(rng.normal(size=3))),
    ]
    # Random topology first, then joints added depth-first: Pinocchio's CRBA (our reference)
    # assumes every subtree occupies contiguous velocity indices.
    parent_of = [int(rng.integers(-1, k)) for k in range(n_joints)]  # -1 = the base

    def dfs(node):
        for child in range(n_joints):
            if parent_of[child] == node:
                yield child
                yield from dfs(child)

    joint_id = {-1: base}
    for k in dfs(-1):
        placement = pin.SE3(pin.Quaternion(unit(rng.normal(size=4))).matrix(), 0.3 * rng.normal(size=3))
        jid = model.addJoint(joint_id[parent_of[k]], makers[k % len(makers)](), placement, f"joint{k}")
        joint_id[k] = jid
        model.appendBodyToJoint(jid, pin.Inertia.Random(), pin.SE3.Identity())
        frame = model.addBodyFrame(f"link{k}", jid, pin.SE3.Identity(), model.addJointFrame(jid, -1))
        tip = pin.SE3(pin.Quaternion(unit(rng.normal(size=4))).matrix(), 0.2 * rng.normal(size=3))
        model.addFrame(pin.Frame(f"tip{k}", jid, frame, tip, pin.FrameType.OP_FRAME))
    return model




def solve_bundled(name: str, model):
    """Solve a bundled mission with the test suite's shared compiled program (all bundled
    missions' slots, 256-node bucket), so every test file reuses one compilation per robot
    and contact structure. ``model``: Borinot's (another robot's missions build their own)."""
    from borinot_jax import missions, solvers
    from borinot_jax.missions.compile import make_solver

    specs = [missions.load_mission(n) for n in missions.bundled_missions()]
    spec = missions.load_mission(name)
    if spec.robot.description.name != "borinot":  # e.g. the E4 jumps' borinot_rail: its own model
        model = None
    m = missions.compile_mission(spec, model, bucket=256, extra_slots=missions.union_slots(specs))
    sol = solvers.solve(m.problem, make_solver(spec), m.xs_init, m.us_init)  # the mission's own solver block
    xs, us = m.trim(sol.xs, sol.us)
    return m, sol, xs, us


#: The bundled missions with contacts: minutes of compile each on a CI core (RESULTS.md
#: "Contacts"); their tests live in their own files so that xdist's ``--dist loadfile`` can run
#: them beside the rest (test_contact_missions.py: perch; test_e4_jump_missions.py: jump_*).
CONTACT_MISSIONS = frozenset({"perch", "jump_50", "jump_70", "jump_90"})


class SolvedMissions(dict):
    """name -> (compiled mission, solution), each bundled mission solved on first use (inside
    the test that first needs it: a contact mission's compile, minutes, is paid under that
    test's own timeout)."""

    def __init__(self, model):
        super().__init__()
        self.model = model

    def __missing__(self, name):
        m, sol, _, _ = solve_bundled(name, self.model)
        self[name] = (m, sol)
        return self[name]


def check_bundled_solution(m, sol) -> None:
    """A bundled mission's solve: converged, the trimmed shapes, controls within their bounds,
    and the dt = 0 padding exact."""
    from borinot_jax import solvers

    assert int(sol.status) == solvers.Status.CONVERGED, sol.describe()
    xs, us = m.trim(sol.xs, sol.us)
    assert xs.shape == (m.n_nodes + 1, 17) and us.shape == (m.n_nodes, 8)
    lb, ub = np.asarray(m.model.u_lb), np.asarray(m.model.u_ub)
    assert np.all(us >= lb - 1e-9) and np.all(us <= ub + 1e-9)
    np.testing.assert_allclose(np.asarray(sol.xs)[-1], xs[-1], atol=1e-12)  # dt = 0 padding is exact
