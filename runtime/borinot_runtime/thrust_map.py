"""The thrust map: rotor thrust [N] and battery voltage [V] <-> the ESC command.

The optimizer and the MPC speak newtons per rotor; PX4 takes a normalised motor command
``u`` in [0, 1] (``ActuatorMotors.control`` with ``THR_MDL_FAC = 0``), the ESCs see PWM
(1075-1949 us on Borinot), and the Borinot fork takes ``actuator_direct_control`` in
[-1, 1] (= 2u - 1). The thrust a command produces falls with the battery voltage, so the map
is a surface (the Borinot paper's method; its coefficients are not published):

    T = sum_{i+j<=3} a_ij x^i y^j,   x = (V - V_c) / V_s,  y = (u - u_c) / u_s     (forward)
    u = sum_{i+j<=3} b_ij x^i t^j,   t = (T - T_c) / T_s                            (inverse)

Both are explicit third-degree polynomials (10 coefficients each) in normalised variables,
so the 400 Hz path does no root finding. The inverse is fitted to the forward surface over
its envelope (not to the noisy samples), and a map is only accepted when the thrust rises
with the command everywhere in the envelope (dT/du > 0) and the forward of the inverse
returns the asked thrust within 1 % of the largest thrust.

- :func:`fit_thrust_map`: normalised least squares on thrust-stand samples, with the RMSE on
  a held-out voltage level, the monotonicity and round-trip checks (:class:`FitReport`).
- :func:`default_thrust_map`: built from the public datasheet points
  (``../shared/docs/runtime_interfaces.md`` §4): PX4's curve ``T = T_max (f u^2 + (1 - f) u)``
  with f = 0.14 (T(0.6) / T(1) = 1196 g / 2110 g), T_max = 16.1 N (the paper's measured full
  throttle, more conservative than the datasheet's 20.7 N) at the 6S nominal 22.2 V, and
  ``T_max(V) ~ (V / 22.2)^2`` (an assumption: rotor speed at a fixed duty scales roughly
  with V), valid for 21.0-25.2 V. Replace it with a stand fit.
- :meth:`ThrustMap.command`: thrusts + voltage -> commands, clamped to what the rotors can
  give at that voltage (and flagged); :meth:`ThrustMap.voltage_ok` is what the runtime checks
  before it arms: outside the fitted voltages the map refuses.
- Files: a versioned YAML (:func:`save_thrust_map`, :func:`load_thrust_map`); stand data as CSV
  with columns ``voltage_v``, ``thrust_n`` and ``command`` (0-1) or ``pwm_us``
  (:func:`read_stand_csv`). ``borinot thrust-map fit STAND.csv --out map.yaml`` runs the fit.

numpy only (no JAX): the runtime's loop imports it.
"""

from __future__ import annotations

import dataclasses
import functools
import io
import math
from pathlib import Path

import numpy as np

from borinot_jax._atomic import atomic_file
from borinot_jax._validate import ConfigError, Node, load_yaml

FORMAT = "borinot-thrust-map/1"
#: (i, j) exponents of the 10 terms x^i y^j of a third-degree surface, in file order.
EXPONENTS = tuple((i, d - i) for d in range(4) for i in range(d, -1, -1))
#: Round-trip tolerance of an accepted map: |T(V, u(T, V)) - T| <= this x the largest thrust.
ROUNDTRIP_TOLERANCE = 0.01
PWM_RANGE_US = (1075.0, 1949.0)  # Borinot's ESC calibration (PWM_MAIN_MIN / MAX)


def _basis(x, y) -> np.ndarray:
    x, y = np.asarray(x, float), np.asarray(y, float)
    return np.stack([x**i * y**j for i, j in EXPONENTS], axis=-1)


def _poly(coeffs, x, y):
    return _basis(x, y) @ coeffs


def _dpoly_dy(coeffs, x, y):
    x, y = np.asarray(x, float), np.asarray(y, float)
    return sum(c * j * x**i * y ** (j - 1) for c, (i, j) in zip(coeffs, EXPONENTS, strict=True) if j > 0)


@dataclasses.dataclass(frozen=True)
class ThrustMap:
    """A fitted thrust surface and its explicit inverse (see the module docstring).

    Attributes:
      forward, inverse: (10,) coefficients in :data:`EXPONENTS` order.
      voltage_v, command, thrust_n: (centre, scale) of each variable's normalisation.
      voltage_range_v: the fitted battery voltages; outside them the map refuses.
      command_range: the fitted commands (normally [0, 1]).
      pwm_range_us: PWM at commands 0 and 1.
      source: where the map comes from (a stand file, the datasheet default).
    """

    forward: np.ndarray
    inverse: np.ndarray
    voltage_v: tuple[float, float]
    command: tuple[float, float]
    thrust_n: tuple[float, float]
    voltage_range_v: tuple[float, float]
    command_range: tuple[float, float] = (0.0, 1.0)
    pwm_range_us: tuple[float, float] = PWM_RANGE_US
    source: str = ""

    def _x(self, voltage_v):
        c, s = self.voltage_v
        return (np.asarray(voltage_v, float) - c) / s

    def thrust(self, voltage_v, command):
        """Thrust [N] of ``command`` at ``voltage_v`` (the forward surface; broadcasts)."""
        c, s = self.command
        return _poly(self.forward, self._x(voltage_v), (np.asarray(command, float) - c) / s)

    def dthrust_dcommand(self, voltage_v, command):
        """dT/du [N per unit command]."""
        c, s = self.command
        return _dpoly_dy(self.forward, self._x(voltage_v), (np.asarray(command, float) - c) / s) / s

    def thrust_range(self, voltage_v) -> tuple[np.ndarray, np.ndarray]:
        """(least, largest) thrust [N] the rotors give at ``voltage_v`` (the command range's ends)."""
        lo, hi = self.command_range
        return self.thrust(voltage_v, lo), self.thrust(voltage_v, hi)

    def voltage_ok(self, voltage_v: float) -> bool:
        """Whether ``voltage_v`` lies in the fitted range (the runtime refuses to arm otherwise)."""
        lo, hi = self.voltage_range_v
        return bool(np.isfinite(voltage_v) and lo <= voltage_v <= hi)

    def _at_voltage(self, voltage_v: float) -> tuple[float, float, np.ndarray]:
        """(least thrust, largest thrust, the inverse as a cubic in t) at one voltage, cached
        for the last voltage (the battery voltage changes slowly: the 400 Hz path then does
        one clip and one Horner evaluation)."""
        cached = self.__dict__.get("_voltage_cache")
        if cached is not None and cached[0] == voltage_v:
            return cached[1]
        x = float(self._x(voltage_v))
        cubic = np.zeros(4)
        for b, (i, j) in zip(self.inverse, EXPONENTS, strict=True):
            cubic[j] += b * x**i
        t_lo, t_hi = (float(t) for t in self.thrust_range(voltage_v))
        value = (t_lo, t_hi, cubic)
        object.__setattr__(self, "_voltage_cache", (voltage_v, value))
        return value

    def command_for(self, thrust_n, voltage_v) -> tuple[np.ndarray, np.ndarray]:
        """Commands for thrusts [N] at ``voltage_v``: (u (...,), saturated (...,) bool).

        The explicit inverse polynomial; the thrust is first clamped to what the rotors give
        at that voltage (``saturated`` flags where it was), the voltage to the fitted range
        (check :meth:`voltage_ok` before flying), and u to the command range. Never raises;
        a non-finite thrust gives the least command, flagged.
        """
        v = float(np.clip(voltage_v, *self.voltage_range_v)) if np.isfinite(voltage_v) else self.voltage_range_v[0]
        t_lo, t_hi, cubic = self._at_voltage(v)
        thrust = np.asarray(thrust_n, float)
        finite = np.isfinite(thrust)
        safe = np.where(finite, thrust, t_lo)
        clamped = np.clip(safe, t_lo, t_hi)
        saturated = ~finite | (np.abs(clamped - safe) > 1e-9 * (1.0 + np.abs(safe)))
        c, s = self.thrust_n
        t = (clamped - c) / s
        u = cubic[0] + t * (cubic[1] + t * (cubic[2] + t * cubic[3]))
        lo, hi = self.command_range
        return np.clip(u, lo, hi), saturated

    def pwm_us(self, command):
        """PWM [us] of normalised commands."""
        lo, hi = self.pwm_range_us
        return lo + np.asarray(command, float) * (hi - lo)

    @staticmethod
    def fork_output(command):
        """The Borinot fork's ``actuator_direct_control`` value in [-1, 1] (= 2u - 1)."""
        return 2.0 * np.asarray(command, float) - 1.0

    def envelope(self, n_voltage: int = 9, n_thrust: int = 41) -> tuple[np.ndarray, np.ndarray]:
        """(V, T) grids over the fitted envelope: every voltage, every thrust the rotors give there."""
        volts = np.linspace(*self.voltage_range_v, n_voltage)
        frac = np.linspace(0.0, 1.0, n_thrust)
        lo, hi = self.thrust_range(volts)
        V = np.repeat(volts[:, None], n_thrust, axis=1)
        return V, lo[:, None] + frac[None, :] * (hi - lo)[:, None]


@dataclasses.dataclass(frozen=True)
class FitReport:
    """How good a fitted map is (all thrusts in N).

    rmse_n: fit residual over all samples. holdout_voltage_v / holdout_rmse_n: the RMSE on one
    voltage level left out of a separate fit (None with fewer than 3 levels). min_dthrust_dcommand:
    the smallest dT/du over the envelope (must be > 0). max_roundtrip_error_n: the largest
    |T(V, u(T, V)) - T| over the envelope; roundtrip_error_fraction: that over the largest thrust.
    """

    samples: int
    voltage_levels: int
    rmse_n: float
    holdout_voltage_v: float | None
    holdout_rmse_n: float | None
    min_dthrust_dcommand: float
    max_roundtrip_error_n: float
    roundtrip_error_fraction: float

    @property
    def problems(self) -> list[str]:
        """Why the map must not be used (empty: it passes)."""
        out = []
        if not self.min_dthrust_dcommand > 0:
            out.append("thrust does not rise with the command everywhere "
                       f"(min dT/du {self.min_dthrust_dcommand:.3g} N)")
        if not self.roundtrip_error_fraction <= ROUNDTRIP_TOLERANCE:
            out.append(f"the inverse misses the asked thrust by up to {100 * self.roundtrip_error_fraction:.2f} % "
                       f"of the largest thrust (limit {100 * ROUNDTRIP_TOLERANCE:g} %)")
        return out


def _normalisation(a) -> tuple[float, float]:
    lo, hi = float(np.min(a)), float(np.max(a))
    return 0.5 * (lo + hi), max(0.5 * (hi - lo), 1e-9)


def _lstsq(x, y, target) -> np.ndarray:
    return np.linalg.lstsq(_basis(x, y), target, rcond=None)[0]


def _fit_forward(voltage, command, thrust, vn, un):
    return _lstsq((voltage - vn[0]) / vn[1], (command - un[0]) / un[1], thrust)


def fit_thrust_map(voltage_v, command, thrust_n, *, holdout_voltage_v: float | None = None,
                   pwm_range_us=PWM_RANGE_US, source: str = "") -> tuple[ThrustMap, FitReport]:
    """Fit a map to stand samples (1-D arrays of equal length; command in [0, 1]).

    ``holdout_voltage_v``: the voltage level left out for the held-out RMSE (default: the
    level nearest the middle of the range, when there are at least 3 levels).
    """
    V, u, T = (np.asarray(a, float).ravel() for a in (voltage_v, command, thrust_n))
    vn, un = _normalisation(V), _normalisation(u)
    forward = _fit_forward(V, u, T, vn, un)
    rmse = float(np.sqrt(np.mean((_poly(forward, (V - vn[0]) / vn[1], (u - un[0]) / un[1]) - T) ** 2)))

    levels = np.unique(np.round(V, 2))
    hold, hold_rmse = None, None
    if len(levels) >= 3:
        hold = float(levels[np.argmin(np.abs(levels - np.mean(levels)))] if holdout_voltage_v is None
                     else levels[np.argmin(np.abs(levels - holdout_voltage_v))])
        out = np.abs(np.round(V, 2) - hold) < 1e-9
        f_in = _fit_forward(V[~out], u[~out], T[~out], vn, un)
        pred = _poly(f_in, (V[out] - vn[0]) / vn[1], (u[out] - un[0]) / un[1])
        hold_rmse = float(np.sqrt(np.mean((pred - T[out]) ** 2)))

    partial = ThrustMap(forward, np.zeros(len(EXPONENTS)), vn, un, (0.0, 1.0), (float(V.min()), float(V.max())),
                        (float(u.min()), float(u.max())), tuple(map(float, pwm_range_us)), source)
    thrust_map = _with_inverse(partial)
    return thrust_map, check(thrust_map, rmse, hold, hold_rmse, len(T), len(levels))


def _with_inverse(m: ThrustMap, n_voltage: int = 21, n_command: int = 81) -> ThrustMap:
    """Fit the inverse polynomial u(V, T) to the forward surface over its envelope."""
    volts = np.linspace(*m.voltage_range_v, n_voltage)
    cmds = np.linspace(*m.command_range, n_command)
    V, U = np.meshgrid(volts, cmds, indexing="ij")
    T = m.thrust(V, U)
    tn = _normalisation(T)
    inverse = _lstsq(m._x(V).ravel(), ((T - tn[0]) / tn[1]).ravel(), U.ravel())
    return dataclasses.replace(m, inverse=inverse, thrust_n=tn)


def check(m: ThrustMap, rmse_n: float = 0.0, holdout_voltage_v=None, holdout_rmse_n=None, samples: int = 0,
          voltage_levels: int = 0) -> FitReport:
    """The envelope checks of a map (monotonicity, round trip) as a :class:`FitReport`."""
    volts = np.linspace(*m.voltage_range_v, 21)
    cmds = np.linspace(*m.command_range, 201)
    V, U = np.meshgrid(volts, cmds, indexing="ij")
    slope = float(np.min(m.dthrust_dcommand(V, U)))
    Ve, Te = m.envelope(21, 101)
    u, _ = np.vectorize(lambda t, v: m.command_for(t, v), otypes=[float, bool])(Te, Ve)
    err = float(np.max(np.abs(m.thrust(Ve, u) - Te)))
    t_max = float(np.max(m.thrust_range(volts)[1]))
    return FitReport(samples, voltage_levels, rmse_n, holdout_voltage_v, holdout_rmse_n, slope, err, err / t_max)


# -- the datasheet default --------------------------------------------------------------------------

DEFAULT_T_MAX_N = 16.1  # the paper's measured full-throttle thrust
DEFAULT_V_REF = 22.2  # 6S nominal
DEFAULT_CURVE_F = 0.14  # PX4's THR_MDL_FAC shape from T(0.6) / T(1) = 1196 g / 2110 g
DEFAULT_VOLTAGE_RANGE_V = (21.0, 25.2)


def datasheet_surface(voltage_v, command):
    """The default's model surface: T_max (V / V_ref)^2 (f u^2 + (1 - f) u) [N]."""
    u = np.asarray(command, float)
    scale = (np.asarray(voltage_v, float) / DEFAULT_V_REF) ** 2
    return DEFAULT_T_MAX_N * scale * (DEFAULT_CURVE_F * u**2 + (1 - DEFAULT_CURVE_F) * u)


@functools.cache
def default_thrust_map() -> ThrustMap:
    """The map fitted to :func:`datasheet_surface` on a grid of its envelope (module docstring)."""
    V, U = np.meshgrid(np.linspace(*DEFAULT_VOLTAGE_RANGE_V, 15), np.linspace(0.0, 1.0, 41), indexing="ij")
    m, _ = fit_thrust_map(V.ravel(), U.ravel(), datasheet_surface(V, U).ravel(),
                          source="datasheet default (runtime_interfaces.md §4): PX4 curve f=0.14, "
                                 "16.1 N at 22.2 V, T_max ~ V^2; replace with a stand fit")
    return m


# -- synthetic stand data (a known surface + noise: the fitter's ground truth in tests) --------------

SYNTHETIC_TRUTH = {"t_max_n": 17.5, "v_ref": 23.0, "voltage_exponent": 1.8, "curve_f": 0.25, "noise_n": 0.05}
SYNTHETIC_VOLTAGES_V = (21.0, 22.0, 23.0, 24.0, 25.0)


def synthetic_truth(voltage_v, command):
    """The known surface behind the shipped synthetic stand file [N]."""
    p = SYNTHETIC_TRUTH
    u = np.asarray(command, float)
    scale = (np.asarray(voltage_v, float) / p["v_ref"]) ** p["voltage_exponent"]
    return p["t_max_n"] * scale * (p["curve_f"] * u**2 + (1 - p["curve_f"]) * u)


def synthetic_stand_csv(seed: int = 0) -> str:
    """The synthetic stand file's text: every voltage of SYNTHETIC_VOLTAGES_V, commands
    0.00..1.00, thrust = :func:`synthetic_truth` + N(0, noise_n), PWM column included."""
    rng = np.random.default_rng(seed)
    lines = ["voltage_v,command,pwm_us,thrust_n"]
    for v in SYNTHETIC_VOLTAGES_V:
        for u in np.round(np.arange(0, 21) * 0.05, 2):
            t = float(synthetic_truth(v, u)) + SYNTHETIC_TRUTH["noise_n"] * rng.normal()
            pwm = PWM_RANGE_US[0] + u * (PWM_RANGE_US[1] - PWM_RANGE_US[0])
            lines.append(f"{v:.2f},{u:.2f},{pwm:.1f},{t:.4f}")
    return "\n".join(lines) + "\n"


SYNTHETIC_STAND = Path(__file__).resolve().parent / "data" / "thrust_stand_synthetic.csv"


# -- files --------------------------------------------------------------------------------------------


def read_stand_csv(path: str | Path, pwm_range_us=PWM_RANGE_US) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(voltage [V], command [0-1], thrust [N]) of a stand CSV (a header row; columns
    ``voltage_v``, ``thrust_n`` and ``command`` or ``pwm_us``, converted with ``pwm_range_us``).

    Raises:
      ConfigError: unreadable file, missing column, non-numbers, non-finite or out-of-range
        values, too few samples (file: column: expectation).
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as err:
        raise ConfigError(path, "", f"cannot read the stand file: {getattr(err, 'strerror', None) or err}") from None
    rows = [r for r in text.splitlines() if r.strip() and not r.lstrip().startswith("#")]
    if not rows:
        raise ConfigError(path, "", "expected a header row and samples, got an empty file")
    header = [h.strip() for h in rows[0].split(",")]
    for need in ("voltage_v", "thrust_n"):
        if need not in header:
            raise ConfigError(path, "header", f"expected a column {need!r}, got {', '.join(header)}")
    if "command" not in header and "pwm_us" not in header:
        raise ConfigError(path, "header", f"expected a column 'command' (0-1) or 'pwm_us', got {', '.join(header)}")
    try:
        data = np.loadtxt(io.StringIO("\n".join(rows[1:])), delimiter=",", ndmin=2)
    except ValueError as err:
        raise ConfigError(path, "samples", f"expected numbers in every column ({err})") from None
    if data.shape[1] != len(header):
        raise ConfigError(path, "samples", f"expected {len(header)} columns per row, got {data.shape[1]}")
    col = {h: data[:, i] for i, h in enumerate(header)}
    if "command" in col:
        u = col["command"]
    else:
        lo, hi = pwm_range_us
        u = (col["pwm_us"] - lo) / (hi - lo)
    V, T = col["voltage_v"], col["thrust_n"]
    for name, a in (("voltage_v", V), ("command", u), ("thrust_n", T)):
        if not np.all(np.isfinite(a)):
            raise ConfigError(path, name, "expected finite numbers, got NaN or inf")
    if np.any((u < -1e-9) | (u > 1 + 1e-9)):
        raise ConfigError(path, "command", f"expected commands in [0, 1] (PWM {pwm_range_us[0]:g}-{pwm_range_us[1]:g} "
                                           f"us), got {u.min():.3g} to {u.max():.3g}")
    if np.any((V < 5) | (V > 60)):
        raise ConfigError(path, "voltage_v", f"expected battery voltages in 5-60 V, got {V.min():.3g} to {V.max():.3g}")
    if np.any((T < -1) | (T > 500)):
        raise ConfigError(path, "thrust_n",
                          f"expected thrusts in newtons (-1 to 500), got {T.min():.3g} to {T.max():.3g}")
    if len(T) < 2 * len(EXPONENTS) or len(np.unique(np.round(V, 2))) < 2:
        raise ConfigError(path, "samples", f"expected at least {2 * len(EXPONENTS)} samples at 2 or more voltages, "
                                           f"got {len(T)} at {len(np.unique(np.round(V, 2)))}")
    return V, np.clip(u, 0.0, 1.0), T


def thrust_map_dict(m: ThrustMap, report: FitReport | None = None) -> dict:
    """The YAML content of a map (and of its fit report)."""
    pair = lambda p: [float(p[0]), float(p[1])]  # noqa: E731
    d = {"format": FORMAT, "source": m.source,
         "terms": [f"x^{i} y^{j}" for i, j in EXPONENTS],
         "forward": {"thrust_n_from": "x = (voltage_v - c) / s, y = (command - c) / s",
                     "coefficients": [float(c) for c in m.forward]},
         "inverse": {"command_from": "x = (voltage_v - c) / s, y = (thrust_n - c) / s",
                     "coefficients": [float(c) for c in m.inverse]},
         "normalisation": {"voltage_v": pair(m.voltage_v), "command": pair(m.command), "thrust_n": pair(m.thrust_n)},
         "valid": {"voltage_v": pair(m.voltage_range_v), "command": pair(m.command_range)},
         "pwm_us": pair(m.pwm_range_us)}
    if report is not None:
        d["fit"] = {k: (None if v is None else (float(v) if isinstance(v, float) else v))
                    for k, v in dataclasses.asdict(report).items()}
    return d


def save_thrust_map(m: ThrustMap, path: str | Path, report: FitReport | None = None) -> Path:
    """Write a map as YAML, atomically."""
    import yaml

    path = Path(path)
    with atomic_file(path) as f:
        f.write(yaml.safe_dump(thrust_map_dict(m, report), sort_keys=False).encode())
    return path


def load_thrust_map(path: str | Path) -> ThrustMap:
    """Read and validate a map file (file: key: expectation errors); its envelope is re-checked."""
    root = Node(load_yaml(path), path)
    keys = root.mapping(required=("format", "forward", "inverse", "normalisation", "valid"),
                        optional=("source", "terms", "pwm_us", "fit"))
    if keys["format"].string() != FORMAT:
        raise keys["format"].error(f"expected {FORMAT!r}, got {keys['format'].value!r}")

    def coeffs(name):
        k = keys[name].mapping(required=("coefficients",), optional=("thrust_n_from", "command_from"))
        return np.array(k["coefficients"].vector(len(EXPONENTS)))

    def pair(node, positive_second=False):
        lo, hi = node.vector(2)
        if not (math.isfinite(lo) and math.isfinite(hi)) or (positive_second and not hi > 0) or \
                (not positive_second and not lo < hi):
            want = "(centre, scale > 0)" if positive_second else "low < high"
            raise node.error(f"expected two finite numbers {want}, got {node.value!r}")
        return float(lo), float(hi)

    norm = keys["normalisation"].mapping(required=("voltage_v", "command", "thrust_n"))
    valid = keys["valid"].mapping(required=("voltage_v", "command"))
    m = ThrustMap(coeffs("forward"), coeffs("inverse"), pair(norm["voltage_v"], True), pair(norm["command"], True),
                  pair(norm["thrust_n"], True), pair(valid["voltage_v"]), pair(valid["command"]),
                  pair(keys["pwm_us"]) if "pwm_us" in keys else PWM_RANGE_US,
                  keys["source"].string() if "source" in keys else str(path))
    problems = check(m).problems
    if problems:
        raise ConfigError(path, "forward", "the map is unusable: " + "; ".join(problems))
    return m


def plot_fit(m: ThrustMap, V, u, T, path: str | Path) -> Path:
    """Stand samples and the fitted curves per voltage level, and the residuals (PNG, atomic)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, res) = plt.subplots(2, 1, figsize=(7, 7), sharex=True, gridspec_kw={"height_ratios": [3, 1]})
    grid = np.linspace(*m.command_range, 101)
    for level in np.unique(np.round(V, 2)):
        sel = np.abs(np.round(V, 2) - level) < 1e-9
        (line,) = ax.plot(grid, m.thrust(level, grid), lw=1.2, label=f"{level:.2f} V")
        ax.plot(u[sel], T[sel], ".", color=line.get_color(), ms=4)
        res.plot(u[sel], T[sel] - m.thrust(V[sel], u[sel]), ".", color=line.get_color(), ms=4)
    ax.set_ylabel("thrust [N]")
    ax.set_title("thrust map: stand samples (dots) and the fitted surface")
    ax.legend(fontsize=8)
    res.axhline(0.0, color="k", lw=0.8)
    res.set_xlabel("command u (PX4 normalised, 0-1)")
    res.set_ylabel("residual [N]")
    fig.tight_layout()
    path = Path(path)
    with atomic_file(path) as f:
        fig.savefig(f, format="png", dpi=110)
    plt.close(fig)
    return path


if __name__ == "__main__":  # regenerate the shipped synthetic stand file
    SYNTHETIC_STAND.parent.mkdir(parents=True, exist_ok=True)
    with atomic_file(SYNTHETIC_STAND) as f:
        f.write(synthetic_stand_csv().encode())
    print(f"wrote {SYNTHETIC_STAND}")
