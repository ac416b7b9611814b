"""The thrust map (runtime/borinot_runtime/thrust_map.py): the fitter against a known surface,
the explicit inverse against the forward surface, the datasheet default against the numbers
derived by hand in the shared doc, the files and the command line."""

import subprocess
import sys

import numpy as np
import pytest
from borinot_runtime import thrust_map as tm

from borinot_jax._validate import ConfigError

NOISE = tm.SYNTHETIC_TRUTH["noise_n"]


@pytest.fixture(scope="module")
def fitted():
    V, u, T = tm.read_stand_csv(tm.SYNTHETIC_STAND)
    return (V, u, T), *tm.fit_thrust_map(V, u, T)


def test_the_shipped_synthetic_stand_file_is_its_generator_output():
    assert tm.SYNTHETIC_STAND.read_text() == tm.synthetic_stand_csv()


def test_the_fit_recovers_the_known_surface_within_the_noise(fitted):
    (V, u, T), m, report = fitted
    assert report.samples == 105 and report.voltage_levels == 5 and not report.problems
    assert 0.5 * NOISE < report.rmse_n < 1.3 * NOISE  # the residual is the noise, not a bias
    assert report.holdout_voltage_v == 23.0 and report.holdout_rmse_n < 2 * NOISE
    Vg, Ug = np.meshgrid(np.linspace(21, 25, 9), np.linspace(0, 1, 51), indexing="ij")
    assert np.max(np.abs(m.thrust(Vg, Ug) - tm.synthetic_truth(Vg, Ug))) < 3 * NOISE
    assert report.min_dthrust_dcommand > 0


def test_the_inverse_returns_the_asked_thrust_and_saturates_beyond_the_rotors(fitted):
    _, m, report = fitted
    V, T = m.envelope(9, 31)
    for v, row in zip(V[:, 0], T, strict=True):
        u, sat = m.command_for(row, v)
        assert not sat.any()
        assert np.max(np.abs(m.thrust(v, u) - row)) <= tm.ROUNDTRIP_TOLERANCE * 20.5
    assert report.roundtrip_error_fraction <= tm.ROUNDTRIP_TOLERANCE
    t_max = float(m.thrust_range(22.0)[1])
    u, sat = m.command_for(np.array([t_max + 1.0, -3.0, np.nan, 5.0]), 22.0)
    assert list(sat) == [True, True, True, False]
    assert u[0] == pytest.approx(1.0, abs=0.01) and u[1] == u[2] == pytest.approx(0.0, abs=0.02)
    # outside the fitted voltages: the map refuses (the runtime checks this before arming),
    # and a command is still given, at the nearest fitted voltage
    assert m.voltage_ok(23.0) and not m.voltage_ok(20.0) and not m.voltage_ok(float("nan"))
    np.testing.assert_array_equal(m.command_for(5.0, 19.0)[0], m.command_for(5.0, 21.0)[0])


def test_the_default_matches_the_hand_derived_datasheet_numbers():
    m = tm.default_thrust_map()
    assert not tm.check(m).problems and m.voltage_range_v == (21.0, 25.2)
    f, t_max = 0.14, 16.1
    # hover (4.81 N per rotor) at 22.2 V: f u^2 + (1 - f) u = 4.81 / 16.1, the quadratic's root
    r = 4.81 / t_max
    u_hover = (-(1 - f) + np.sqrt((1 - f) ** 2 + 4 * f * r)) / (2 * f)
    assert abs(u_hover - 0.33) < 0.005  # the shared doc's "about 0.33 (PWM about 1363)"
    u, _ = m.command_for(4.81, 22.2)
    assert abs(float(u) - u_hover) < 0.005
    assert abs(float(m.pwm_us(u)) - 1363) < 5
    assert float(m.thrust_range(22.2)[1]) == pytest.approx(t_max, rel=0.01)
    assert float(m.thrust_range(25.2)[1]) == pytest.approx(t_max * (25.2 / 22.2) ** 2, rel=0.01)


def test_command_conversions():
    m = tm.default_thrust_map()
    np.testing.assert_allclose(m.pwm_us([0.0, 0.5, 1.0]), [1075.0, 1512.0, 1949.0])
    np.testing.assert_allclose(m.fork_output([0.0, 0.5, 1.0]), [-1.0, 0.0, 1.0])


def test_a_surface_that_falls_with_the_command_is_refused(tmp_path):
    V, U = np.meshgrid([21.0, 23.0, 25.0], np.linspace(0, 1, 11), indexing="ij")
    T = 10 * np.sin(3.0 * U) * V / 23  # rises, then falls past u = 0.52
    _, report = tm.fit_thrust_map(V.ravel(), U.ravel(), T.ravel())
    assert any("does not rise" in p for p in report.problems)
    csv = tmp_path / "bad.csv"
    csv.write_text("voltage_v,command,thrust_n\n" + "".join(f"{v},{u},{t}\n" for v, u, t in
                                                             zip(V.ravel(), U.ravel(), T.ravel(), strict=True)))
    out = tmp_path / "map.yaml"
    r = subprocess.run([sys.executable, "-m", "borinot_jax.cli", "thrust-map", "fit", str(csv), "--out", str(out)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 3 and "does not rise" in r.stderr and not out.exists()


def test_map_files_round_trip_and_damaged_ones_are_refused(fitted, tmp_path):
    _, m, report = fitted
    path = tm.save_thrust_map(m, tmp_path / "map.yaml", report)
    again = tm.load_thrust_map(path)
    V, T = m.envelope(5, 11)
    np.testing.assert_allclose(again.command_for(T[2], V[2, 0])[0], m.command_for(T[2], V[2, 0])[0], rtol=1e-12)
    text = path.read_text()
    for old, new, where in (("borinot-thrust-map/1", "borinot-thrust-map/9", "format"),
                            ("voltage_v:\n  - 21.0", "voltage_v:\n  - 26.0", "valid.voltage_v")):
        bad = tmp_path / "bad.yaml"
        bad.write_text(text.replace(old, new, 1))
        with pytest.raises(ConfigError, match=where.replace(".", r"\.")):
            tm.load_thrust_map(bad)
    lines = text.splitlines()
    i = lines.index("forward:") + 3  # drop one forward coefficient
    bad.write_text("\n".join(lines[:i] + lines[i + 1:]))
    with pytest.raises(ConfigError, match="forward.coefficients"):
        tm.load_thrust_map(bad)


@pytest.mark.parametrize("text,match", [
    ("voltage_v,command\n22,0.5\n", "thrust_n"),
    ("voltage_v,thrust_n\n22,5\n", "command"),
    ("voltage_v,command,thrust_n\n" + "22,0.5,nan\n" * 30, "finite"),
    ("voltage_v,command,thrust_n\n" + "22,1.5,5\n23,0.5,5\n" * 15, r"\[0, 1\]"),
    ("voltage_v,command,thrust_n\n22,0.5,5\n", "at least"),
    ("voltage_v,command,thrust_n\n22,0.5,five\n", "numbers"),
    ("", "empty"),
])
def test_bad_stand_files_are_refused_clearly(tmp_path, text, match):
    path = tmp_path / "stand.csv"
    path.write_text(text)
    with pytest.raises(ConfigError, match=match):
        tm.read_stand_csv(path)


def test_pwm_columns_are_converted_with_the_pwm_range(tmp_path):
    text = tm.synthetic_stand_csv()
    rows = [line.split(",") for line in text.splitlines()]
    path = tmp_path / "pwm.csv"
    path.write_text("\n".join(",".join([r[0], r[2], r[3]]) for r in rows) + "\n")  # no command column
    V, u, T = tm.read_stand_csv(path)
    V0, u0, T0 = tm.read_stand_csv(tm.SYNTHETIC_STAND)
    np.testing.assert_allclose(u, u0, atol=1e-4)


def test_the_command_line_fits_and_shows(tmp_path):
    out, plot = tmp_path / "map.yaml", tmp_path / "map.png"
    r = subprocess.run([sys.executable, "-m", "borinot_jax.cli", "thrust-map", "fit", "synthetic", "--out", str(out),
                        "--plot", str(plot)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "held-out 23.00 V" in r.stdout and plot.stat().st_size > 10_000
    r = subprocess.run([sys.executable, "-m", "borinot_jax.cli", "thrust-map", "show", str(out)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and "valid for 21.00-25.00 V" in r.stdout, r.stderr
