"""Design studies: study-file validation, design parameters against Pinocchio's inertia algebra,
metric gradients through the solver against central differences, resuming, and ``borinot study``."""

import json

import numpy as np
import pytest

from borinot_jax import cli
from borinot_jax._validate import ConfigError
from borinot_jax.studies import load_study, load_study_file

pytestmark = pytest.mark.timeout(900)

TINY_MISSION = """\
name: tiny
robot: borinot
dt_s: 0.05
initial_state: {}
defaults:
  reg_state: {kind: state, weight: 0.1, ref: initial}
  reg_control: {kind: control, weight: 0.01, ref: hover}
stages:
  - {name: climb, duration_s: 0.4, kind: navigation}
  - name: hold
    duration_s: 0.2
    kind: task
    costs:
      base_placement: {kind: frame_placement, frame: borinot__base_link, weight: 2000, position_m: [0.3, 0, 0.3]}
"""

TINY_STUDY = """\
name: tiny_study
missions:
  - {mission: tiny.yaml}
parameters:
  tip_mass: {kind: end_mass, frame: flying_arm_2__ee, bounds: [0.0, 0.3], unit: kg}
  link1_length: {kind: link_length, joint: flying_arm_2__j_bl_link1, bounds: [0.12, 0.22]}
metrics: [cost, energy_j, peak_power_w, peak_torque_nm, peak_tilt_deg]
sweep: {kind: grid, points: 2}
gradient_check: {at: [[0.1, 0.17]], step: 1.0e-4}
solver: {max_iter: 150, th_stop: 1.0e-16}
batch: 4
"""


def write_study(folder, text=TINY_STUDY):
    (folder / "tiny.yaml").write_text(TINY_MISSION)
    f = folder / "study.yaml"
    f.write_text(text)
    return f


def test_bundled_studies_are_valid():
    for name in ("tail_end_mass", "tail_design"):
        spec = load_study(name)
        assert spec.parameters and spec.missions and len(spec.sweep_designs()) > 0


@pytest.mark.parametrize("edit, path, message", [
    (("kind: end_mass", "kind: end_mas"), "parameters.tip_mass.kind", "did you mean 'end_mass'"),
    (("joint: flying_arm_2__j_bl_link1", "joint: j_bl_link1"), "parameters.link1_length.joint", "unknown joint"),
    (("bounds: [0.0, 0.3]", "bounds: [0.3, 0.0]"), "parameters.tip_mass.bounds", "lower <= upper"),
    (("unit: kg", "unit: g"), "parameters.tip_mass.unit", "SI units"),
    (("metrics: [cost,", "metrics: [costs,"), "metrics[0]", "did you mean 'cost'"),
    (("points: 2", "points: 100000"), "sweep.points", "at most"),
    (("at: [[0.1, 0.17]]", "at: [[0.5, 0.17]]"), "<root>", "outside its bounds"),
    (("mission: tiny.yaml", "mission: tinny.yaml"), "missions[0].mission", "no bundled mission or file"),
])
def test_study_files_are_validated_before_any_work(tmp_path, edit, path, message):
    f = write_study(tmp_path, TINY_STUDY.replace(*edit))
    with pytest.raises(ConfigError) as err:
        load_study_file(f)
    assert err.value.path == path and message in err.value.message and err.value.file == str(f)


def test_actuator_limits_are_for_sweeps_only(tmp_path):
    text = TINY_STUDY + "optimise: {objective: {energy_j: 1.0}}\n"
    text = text.replace("link1_length: {kind: link_length, joint: flying_arm_2__j_bl_link1, bounds: [0.12, 0.22]}",
                        "tau1: {kind: torque_limit, joint: flying_arm_2__j_bl_link1, bounds: [1.0, 3.0]}")
    with pytest.raises(ConfigError, match="sweeps only"):
        load_study_file(write_study(tmp_path, text))


def test_design_parameters_move_mass_and_geometry_like_pinocchio():
    """An added tip mass: Pinocchio's spatial-inertia sum. A link length: the child joint lands at
    the new length, the nominal length is the identity, and the stretched inertia is the
    stretched point cloud's (an independent sample of the body's mass distribution)."""
    import jax.numpy as jnp
    import pinocchio as pin

    from borinot_jax.dynamics import load_robot
    from borinot_jax.studies.design import ParameterSpec, apply_parameter, nominal_values

    model = load_robot("borinot")
    f = model.frame_id("flying_arm_2__ee")
    b = model.frame_bodies[f]
    tip = ParameterSpec("tip", "end_mass", 0.0, 1.0, frame="flying_arm_2__ee")
    m2 = apply_parameter(model, tip, jnp.asarray(0.2))
    body = pin.Inertia(float(model.body_mass[b]), np.asarray(model.body_com[b]), np.asarray(model.body_inertia[b]))
    point = pin.Inertia(0.2, np.asarray(model.frame_translation[f]), np.zeros((3, 3)))
    total = body + point
    assert float(m2.body_mass[b]) == pytest.approx(total.mass, abs=1e-14)
    np.testing.assert_allclose(m2.body_com[b], total.lever, atol=1e-14)
    np.testing.assert_allclose(m2.body_inertia[b], total.inertia, atol=1e-14)

    length = ParameterSpec("l1", "link_length", 0.05, 0.5, joint="flying_arm_2__j_bl_link1")
    nominal = nominal_values(model, (length,))[0]
    same = apply_parameter(model, length, jnp.asarray(nominal))
    for leaf in ("joint_translation", "frame_translation", "body_com", "body_inertia"):
        np.testing.assert_allclose(getattr(same, leaf), getattr(model, leaf), atol=1e-14)
    longer = apply_parameter(model, length, jnp.asarray(0.25))
    child = model.children(1)[0]
    assert float(jnp.linalg.norm(longer.joint_translation[child])) == pytest.approx(0.25, abs=1e-14)
    # six point masses with the body's mass, COM and inertia (c +- a_i v_i along the principal
    # axes of its second moment), stretched as points, weighed again
    I, c, m = np.asarray(model.body_inertia[1]), np.asarray(model.body_com[1]), float(model.body_mass[1])
    w, V = np.linalg.eigh(0.5 * np.trace(I) * np.eye(3) - I)
    a = np.sqrt(3 * np.maximum(w, 0) / m)
    cloud = np.concatenate([c + a[i] * V[:, i] * sign for i in range(3) for sign in (1, -1)]).reshape(6, 3)
    e = np.asarray(model.joint_translation[child]) / nominal
    s = 0.25 / nominal
    stretched = cloud + (s - 1) * (cloud @ e)[:, None] * e
    cc = stretched.mean(0)
    d = stretched - cc
    S2 = m / 6 * d.T @ d
    np.testing.assert_allclose(longer.body_com[1], cc, atol=1e-12)
    np.testing.assert_allclose(longer.body_inertia[1], np.trace(S2) * np.eye(3) - S2, atol=1e-14)


@pytest.fixture(scope="module")
def tiny_study_run(tmp_path_factory):
    from borinot_jax.studies import run_study

    folder = tmp_path_factory.mktemp("study")
    spec = load_study_file(write_study(folder))
    lines = []
    summary = run_study(spec, folder / "out", log=lines.append)
    return spec, folder, summary, lines


def test_metric_gradients_through_the_solver_match_central_differences(tiny_study_run):
    """Every metric's gradient (implicit adjoint through the solver, not only the envelope
    theorem) against a central difference of re-solved optima, step 1e-4 of each range."""
    _, _, summary, _ = tiny_study_run
    rows = summary["gradient_check"]["rows"]
    assert {r["metric"] for r in rows} == {"cost", "energy_j", "peak_power_w", "peak_torque_nm", "peak_tilt_deg"}
    assert {r["parameter"] for r in rows} == {"tip_mass", "link1_length"}
    assert all(abs(r["central_difference"]) > 1e-3 for r in rows), "the test needs non-trivial gradients"
    assert summary["gradient_check"]["worst_relative_error"] < 1e-5


def test_an_interrupted_study_resumes_without_recomputing(tiny_study_run):
    from borinot_jax.studies import run_study

    spec, folder, first, _ = tiny_study_run
    results = folder / "out" / "results.jsonl"
    n = len(results.read_text().splitlines())
    assert n == 4 + 1 + 4  # the 2 x 2 grid, the checked design and its four neighbours
    lines = []
    again = run_study(spec, folder / "out", log=lines.append)
    assert any("resuming: 9 designs" in line for line in lines)
    assert not any("new designs" in line for line in lines), lines
    assert again["designs"] == first["designs"]
    # cut the file as a kill in the middle of a write would: the cut design is solved again, alone
    text = results.read_text().splitlines()
    results.write_text("\n".join(text[:3]) + "\n" + text[3][: len(text[3]) // 2])
    lines = []
    third = run_study(spec, folder / "out", log=lines.append)
    assert any("sweep: 1/1 new designs" in line for line in lines), lines
    np.testing.assert_allclose([d["metrics"]["tiny"]["cost"] for d in third["designs"]],
                               [d["metrics"]["tiny"]["cost"] for d in first["designs"]], rtol=1e-12)
    # other solver settings: nothing is reused (the lines stay in the file)
    import dataclasses

    from borinot_jax.studies.run import StudyRunner

    lines = []
    other = StudyRunner(dataclasses.replace(spec, th_stop=1e-10), folder / "out", log=lines.append)
    assert not other.cache and any("ignored 9 designs" in line for line in lines), lines


def test_the_command_line_prints_a_json_summary_and_refuses_bad_files(tiny_study_run, tmp_path, capsys):
    _, folder, _, _ = tiny_study_run  # every design is in the results file: nothing is solved again
    code = cli.main(["study", str(folder / "study.yaml"), "--out", str(folder / "out"), "--json", "--no-plot", "--no-cache"])
    out = capsys.readouterr().out.strip().splitlines()[-1]
    summary = json.loads(out)
    assert code in (cli.EXIT_OK, cli.EXIT_NOT_CONVERGED)
    assert {"status", "designs", "best", "wall_s"} <= set(summary)
    d = summary["designs"][0]
    assert set(d["design"]) == {"tip_mass", "link1_length"}
    assert set(d["gradients"]["tiny"]["energy_j"]) == {"tip_mass", "link1_length"}
    bad = write_study(tmp_path, TINY_STUDY.replace("kind: end_mass", "kind: tip"))
    assert cli.main(["study", str(bad)]) == cli.EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert "parameters.tip_mass.kind" in err and "Traceback" not in err
    assert cli.main(["study", "no_such_study"]) == cli.EXIT_BAD_INPUT
    assert "no bundled study" in capsys.readouterr().err


def test_smooth_peaks_bound_the_true_maximum():
    import jax.numpy as jnp

    from borinot_jax.studies.metrics import softmax_peak

    x = jnp.asarray(np.random.default_rng(1).normal(size=200))
    for scale in (0.01, 0.1, 1.0):
        s = float(softmax_peak(x, scale))
        assert float(x.max()) - scale * np.log(200) - 1e-12 <= s <= float(x.max()) + 1e-12
    mask = jnp.arange(200) < 100
    assert float(softmax_peak(x, 1e-3, mask)) == pytest.approx(float(x[:100].max()), abs=1e-2)


def test_designs_split_over_two_devices_match_one_device(tiny_study_run, tmp_path):
    """The same sweep with the designs sharded over two (host) devices: the same optima."""
    import os
    import subprocess
    import sys

    _, _, first, _ = tiny_study_run
    f = write_study(tmp_path, TINY_STUDY.replace("gradient_check: {at: [[0.1, 0.17]], step: 1.0e-4}\n", ""))
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2", BORINOT_FULL_EXIT="1")
    res = subprocess.run([sys.executable, "-m", "borinot_jax.cli", "study", str(f), "--out", str(tmp_path / "out"),
                          "--json", "--no-plot", "--no-cache"], capture_output=True, text=True, env=env, timeout=800)
    assert res.returncode in (cli.EXIT_OK, cli.EXIT_NOT_CONVERGED), res.stderr[-2000:]
    assert "2 devices" in res.stderr, res.stderr[-2000:]
    two = {json.dumps(d["design"], sort_keys=True): d for d in json.loads(res.stdout.strip().splitlines()[-1])["designs"]}
    one = {json.dumps(d["design"], sort_keys=True): d for d in first["designs"] if d["phase"] == "sweep"}
    assert set(two) == set(one) and len(one) == 4
    for k, d in one.items():
        for metric, v in d["metrics"]["tiny"].items():
            assert two[k]["metrics"]["tiny"][metric] == pytest.approx(v, rel=1e-9, abs=1e-12), (k, metric)
        assert two[k]["gradients"]["tiny"]["cost"]["tip_mass"] == pytest.approx(d["gradients"]["tiny"]["cost"]["tip_mass"],
                                                                                 rel=1e-7)
