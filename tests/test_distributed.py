"""``borinot study --distributed`` (issue 21): two JAX processes on localhost (``jax.distributed``,
gloo collectives over TCP) give the single-process results, a lost process ends the run with one
clear line and keeps what was computed, and the run resumes from the results file.

The study is small on purpose (the bare platform, 12 nodes), yet its program compiles in each
process (one core each, minutes): that test runs with ``BORINOT_TEST_DISTRIBUTED_STUDY=1``; the
batch API's two-process test (a pendulum, seconds) runs always."""

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from borinot_jax import cli
from borinot_jax._distributed import cluster_config

from .test_studies import TINY_MISSION

#: test_studies.py's tiny mission on the bare platform (a smaller program to compile)
MISSION = TINY_MISSION.replace("name: tiny\nrobot: borinot\n", "name: tiny_platform\nrobot: borinot_platform\n")
assert MISSION != TINY_MISSION

STUDY = """\
name: tiny_distributed
missions:
  - {mission: tiny_platform.yaml}
parameters:
  payload: {kind: end_mass, frame: borinot__base_link, bounds: [0.0, 0.5], unit: kg}
  arm: {kind: rotor_arm, bounds: [0.15, 0.25], unit: m}
metrics: [cost, energy_j, peak_tilt_deg]
sweep: {kind: grid, points: 3}
optimise:
  objective: {energy_j: 1.0}
  start: nominal
  max_iter: 3
solver: {max_iter: 100, th_stop: 1.0e-10}
batch: 2
"""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _command(folder, out, *extra):
    return [sys.executable, "-m", "borinot_jax.cli", "study", str(folder / "study.yaml"), "--out", str(out), "--json",
            "--no-plot", "--cache-dir", str(folder / "cache"), *extra]


def _env(**extra):
    env = {k: v for k, v in os.environ.items() if not k.startswith(("SLURM_", "OMPI_", "JAX_"))}
    return dict(env, BORINOT_FULL_EXIT="1", **extra)


def _start_processes(folder, out, n=2, *extra):
    port = _free_port()
    return [subprocess.Popen(_command(folder, out, "--distributed", "--coordinator", f"127.0.0.1:{port}",
                                      "--num-processes", str(n), "--process-id", str(i), *extra),
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_env(),
                             start_new_session=True) for i in range(n)]


def _finish(procs, timeout):
    outs = []
    for p in procs:
        try:
            out, err = p.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            for q in procs:
                os.killpg(q.pid, signal.SIGKILL)
            raise
        outs.append((p.returncode, out, err))
    return outs


def _designs(stdout: str) -> dict:
    summary = json.loads(stdout.strip().splitlines()[-1])
    return {json.dumps(d["design"], sort_keys=True): d for d in summary["designs"]}


@pytest.fixture
def clean_cluster_env(monkeypatch):
    for k in list(os.environ):
        if k.startswith(("SLURM_", "OMPI_", "JAX_COORDINATOR", "JAX_NUM_PROCESSES", "JAX_PROCESS_ID")):
            monkeypatch.delenv(k)


@pytest.mark.parametrize("argv,message", [
    (["--distributed"], "no cluster to join: give --coordinator HOST:PORT, --num-processes N, --process-id I"),
    (["--distributed", "--coordinator", "node01", "--num-processes", "2", "--process-id", "0"], "expected HOST:PORT"),
    (["--distributed", "--coordinator", "node01:123", "--num-processes", "2", "--process-id", "2"], "0 <= id < num_processes"),
    (["--distributed", "--coordinator", "node01:123", "--num-processes", "two", "--process-id", "0"], "--num-processes: expected an integer"),
    (["--distributed", "--coordinator", "node01:123", "--num-processes", "2", "--process-id", "0",
      "--heartbeat-timeout", "0"], "--heartbeat-timeout: expected a whole number"),
    (["--num-processes", "2"], "need --distributed"),
])
def test_distributed_options_are_checked_before_any_work(clean_cluster_env, tmp_path, capsys, argv, message):
    assert cli.main(["study", "tail_end_mass", "--out", str(tmp_path / "o"), *argv]) == cli.EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "o").exists()


def test_cluster_values_come_from_the_environment_and_else_from_jax_detection():
    env = {"JAX_COORDINATOR_ADDRESS": "10.0.0.1:4000", "JAX_NUM_PROCESSES": "4", "JAX_PROCESS_ID": "3"}
    c = cluster_config(environ=env)
    assert (c.coordinator, c.num_processes, c.process_id, c.detected) == ("10.0.0.1:4000", 4, 3, False)
    assert cluster_config(process_id=1, environ=env).process_id == 1  # an option wins
    c = cluster_config(environ={"SLURM_JOB_ID": "77"})  # SLURM: JAX fills in the rest
    assert c.detected and c.coordinator is None


def _one_core(i):
    allowed = sorted(os.sched_getaffinity(0))
    return lambda: os.sched_setaffinity(0, {allowed[i % len(allowed)]})


@pytest.mark.timeout(600)
def test_a_batch_solved_by_two_processes_equals_its_problems_solved_one_by_one(tmp_path):
    """``solvers.solve_batch`` under ``jax.distributed``: two processes, one device each, split a
    batch of seven pendulum swing-ups (padded to eight) and both get the whole solution back,
    each element as if solved alone (iterates, cost, iterations, status)."""
    port = _free_port()
    procs = [subprocess.Popen([sys.executable, "-m", "tests.distributed_batch_worker", f"127.0.0.1:{port}", "2", str(i),
                               str(tmp_path / f"p{i}.npz")], cwd=Path(__file__).parent.parent, env=_env(BORINOT_NO_PIN="1"),
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
                              preexec_fn=_one_core(i)) for i in range(2)]
    for rc, _, err in _finish(procs, timeout=540):
        assert rc == 0, err[-3000:]
    p0, p1 = (np.load(tmp_path / f"p{i}.npz") for i in range(2))
    for k in ("xs", "us", "cost", "iterations", "status"):
        np.testing.assert_array_equal(p0[f"batched_{k}"], p1[f"batched_{k}"])  # the same whole solution on both
        tol = dict(atol=1e-12) if k in ("xs", "us") else dict(rtol=1e-12)
        np.testing.assert_allclose(p0[f"batched_{k}"], p0[f"single_{k}"], **tol, err_msg=k)
    assert len(set(p0["batched_iterations"].tolist())) > 2  # the elements stopped independently


@pytest.mark.slow
@pytest.mark.timeout(2400)
@pytest.mark.skipif(not os.environ.get("BORINOT_TEST_DISTRIBUTED_STUDY"),
                    reason="≈ 1000 s of CPU (the study compiles in three processes); BORINOT_TEST_DISTRIBUTED_STUDY=1 "
                           "runs it (CI does not: its 90 minutes have no room for it)")
def test_two_processes_survive_a_lost_process_resume_and_give_the_single_process_results(tmp_path):
    folder = tmp_path
    (folder / "tiny_platform.yaml").write_text(MISSION)
    (folder / "study.yaml").write_text(STUDY)

    # 1. two processes, one device each; process 1 stops answering (SIGSTOP: a hung host) once
    # the first batch is saved: process 0 ends within the heartbeat timeout with one line saying
    # so, and keeps every design it had
    out = folder / "two"
    procs = _start_processes(folder, out, 2, "--heartbeat-timeout", "5")
    results = out / "results.jsonl"
    deadline = time.monotonic() + 1000
    while not (results.exists() and results.read_text().strip()):
        assert time.monotonic() < deadline and procs[0].poll() is None, procs[0].communicate()
        time.sleep(0.01)
    os.killpg(procs[1].pid, signal.SIGSTOP)
    try:
        rc, _, err = _finish(procs[:1], timeout=300)[0]
    finally:
        os.killpg(procs[1].pid, signal.SIGKILL)
        procs[1].wait()
    assert rc == cli.EXIT_PROCESS_LOST, err[-3000:]
    last = err.strip().splitlines()[-1]
    assert last.startswith("error: borinot study --distributed: process 0 of 2 stopped: JAX's distributed service "
                           "lost another process"), err[-3000:]
    assert "run the same command again on every host to resume" in last
    assert "Check failure" not in err and "The tasks have crashed" not in err  # the native log: in the log file
    assert "Check failure" in (out / "logs" / "process-0.log").read_text()
    saved = [json.loads(line) for line in results.read_text().splitlines()]
    assert 2 <= len(saved) < 9 and f"{len(saved)} designs are saved" in last

    # 2. the same command again resumes (nothing saved is recomputed) and finishes: the sweep
    # and the optimisation (one design at a time, on each process, process 0's result shared)
    (rc0, out0, err0), (rc1, out1, err1) = _finish(_start_processes(folder, out), timeout=1200)
    assert rc0 in (cli.EXIT_OK, cli.EXIT_NOT_CONVERGED) and rc1 == rc0, (rc0, err0[-3000:], rc1, err1[-3000:])
    assert f"resuming: {len(saved)} designs read back" in err0, err0[-2000:]
    assert "over 2 devices (cpu) of 2 processes" in err0, err0[-2000:]
    assert out1.strip() == "" and "sweep" not in err1  # process 0 speaks for the run
    assert (out / "summary.json").exists() and (out / "logs" / "process-1.log").exists()
    two = _designs(out0)

    # 3. one process with two devices: the same per-device programs, so the same numbers to the
    # bit (metrics, gradients, iterations, statuses; the optimisation's path included)
    one = subprocess.run(_command(folder, folder / "one"), capture_output=True, text=True, timeout=1200,
                         env=_env(XLA_FLAGS="--xla_force_host_platform_device_count=2"))
    assert one.returncode == rc0, one.stderr[-3000:]
    ref = _designs(one.stdout)
    assert set(two) == set(ref) and len(ref) >= 9 + 1
    for k, d in ref.items():
        assert two[k]["metrics"] == d["metrics"] and two[k]["gradients"] == d["gradients"], k
        assert two[k]["iterations"] == d["iterations"] and two[k]["status"] == d["status"], k
