"""The margin spec a certified gain set must meet, and the check of gains against it.

A :class:`MarginSpec` bundles the requirements of issue 3 (gain, phase and delay margins, the
sensitivity peak Ms, a minimum bandwidth and a torque-saturation check); it loads from TOML
(``configs/margins.toml``) with :func:`load_margin_spec`. :func:`spec_violations` compares
margins of ``N`` candidates x ``M`` plants with it, and :func:`step_peak_torque` computes the
torque peak of the saturation check.

Torque check
------------
For a reference step of ``r = step_size_rad`` from rest, the discrete law of
:mod:`toolkit.pid` has the derivative on the measurement, so the step does not kick the
derivative: the first torque is ``u_0 = Kp r + Ki dt r`` (``e_0 = r``, ``I_0 = Ki dt r``,
``v_0 = 0``). Afterwards the torque follows the linear closed loop from reference to
computed torque::

    U/R = (Kp (z - 1) + Ki dt z) (z - a) z^d Pd(z) / (Cn(z) Pn(z) + Cd(z) Pd(z))

(``C = Cn/Cd`` the full PID with its delay, ``P = Pn/Pd`` the ZOH plant). The peak of ``|u|``
is the maximum of ``u_0`` and the peak of this response simulated for ``horizon_s``
(:func:`step_peak_torque`, vectorised over all loops; the torque settles to ``k r``, well
below any limit, so a short horizon captures the peak of a spec-meeting, well-damped loop).
Without a plant the check falls back to the first torque ``u_0``, exact at ``k = 0`` and a
lower bound of the peak in general.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from toolkit.errors import ToolkitInputError
from toolkit.margins import Margins
from toolkit.pid import PIDConfig
from toolkit.pid_ss import reference_step
from toolkit.plants import PlantFamily, joint_plant_arrays

__all__ = [
    "CONSTRAINTS",
    "MarginSpec",
    "SpecCheck",
    "load_margin_spec",
    "spec_violations",
    "step_peak_torque",
]

#: Names of the spec constraints, in the order they are reported.
CONSTRAINTS = (
    "stable",
    "gain_margin",
    "phase_margin",
    "ms",
    "delay_margin",
    "bandwidth",
    "torque",
)


@dataclass(frozen=True)
class MarginSpec:
    """Requirements on every loop of a plant family.

    Parameters
    ----------
    min_gain_margin_db : float
        Gain margin, dB, compared in absolute value: the engine reports the crossing with the
        smallest ``|log GM|``, which for the open-loop-unstable stance plants is a gain
        *reduction* margin (negative dB); both directions must keep this distance.
    min_phase_margin_deg : float
        Phase margin, degrees.
    max_ms : float
        Peak of the sensitivity ``|1 / (1 + L)|``.
    min_delay_margin_s : float
        Extra loop delay tolerated, s (default 2 ms = two samples at 1 kHz).
    min_bandwidth_rad_s : float
        Minimum gain-crossover frequency, the bandwidth proxy, rad/s.
    step_size_rad : float
        Reference step of the torque-saturation check, rad.
    torque_limit : float or None
        Torque limit of the check, N m; ``None`` takes the robot's actuator limit per group.
    horizon_s : float
        Length of the simulated step response of the torque check, s.

    Examples
    --------
    >>> MarginSpec().max_ms
    2.0
    >>> MarginSpec(max_ms=0.5)
    Traceback (most recent call last):
    ...
    toolkit.errors.ToolkitInputError: max_ms must be > 1, got 0.5
    """

    min_gain_margin_db: float = 6.0
    min_phase_margin_deg: float = 45.0
    max_ms: float = 2.0
    min_delay_margin_s: float = 0.002
    min_bandwidth_rad_s: float = 10.0
    step_size_rad: float = 0.1
    torque_limit: float | None = None
    horizon_s: float = 0.2

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "torque_limit" and value is None:
                continue
            if isinstance(value, bool) or not isinstance(value, int | float | np.floating):
                raise ToolkitInputError(f"{f.name} must be a number, got {value!r}")
            if not math.isfinite(value):
                raise ToolkitInputError(f"{f.name} must be finite, got {value!r}")
            object.__setattr__(self, f.name, float(value))
        if self.max_ms <= 1.0:
            raise ToolkitInputError(f"max_ms must be > 1, got {self.max_ms}")
        if not 0.0 <= self.min_phase_margin_deg < 180.0:
            raise ToolkitInputError(
                f"min_phase_margin_deg must lie in [0, 180), got {self.min_phase_margin_deg}"
            )
        for name in ("min_gain_margin_db", "min_delay_margin_s", "min_bandwidth_rad_s"):
            if getattr(self, name) < 0:
                raise ToolkitInputError(f"{name} must be >= 0, got {getattr(self, name)}")
        for name in ("step_size_rad", "horizon_s"):
            if getattr(self, name) <= 0:
                raise ToolkitInputError(f"{name} must be > 0, got {getattr(self, name)}")
        if self.torque_limit is not None and self.torque_limit <= 0:
            raise ToolkitInputError(f"torque_limit must be > 0, got {self.torque_limit}")

    @property
    def max_mt(self) -> float:
        """The complementary-sensitivity peak that guarantees the phase margin.

        ``|T| <= 1 / (2 sin(PM / 2))`` keeps ``L`` off the unit-circle arc within ``PM`` of
        ``-1``; used as a (sufficient) design constraint.

        >>> round(MarginSpec().max_mt, 4)
        1.3066
        """
        return 1.0 / (2.0 * math.sin(math.radians(self.min_phase_margin_deg) / 2.0))

    def to_dict(self) -> dict[str, float | None]:
        """Plain fields (the JSON/TOML form)."""
        return asdict(self)

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any], source: str = "spec") -> MarginSpec:
        """Build from a mapping, rejecting unknown keys with their name.

        >>> MarginSpec.from_mapping({"max_ms": 1.8}).max_ms
        1.8
        >>> MarginSpec.from_mapping({"max_mss": 1.8})  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        toolkit.errors.ToolkitInputError: spec: unknown key 'max_mss' (known: ...)
        """
        known = [f.name for f in fields(cls)]
        for key in data:
            if key not in known:
                raise ToolkitInputError(
                    f"{source}: unknown key {key!r} (known: {', '.join(known)})"
                )
        try:
            return cls(**dict(data))
        except ToolkitInputError as exc:
            raise ToolkitInputError(f"{source}: {exc}") from None

    def limit_for(self, actuator_limit: float) -> float:
        """The torque limit of the check for a group whose actuator saturates at the given."""
        return float(actuator_limit if self.torque_limit is None else self.torque_limit)


def load_margin_spec(path: str | Path) -> MarginSpec:
    """Read a :class:`MarginSpec` from a TOML file (a ``[spec]`` table or top-level keys).

    Raises
    ------
    ToolkitInputError
        For a missing or malformed file, an unknown key, a wrong type or a non-finite value,
        naming the file and the key.

    Examples
    --------
    >>> import tempfile, os
    >>> d = tempfile.mkdtemp(); p = os.path.join(d, "m.toml")
    >>> _ = open(p, "w").write("[spec]\\nmax_ms = 1.8\\n")
    >>> load_margin_spec(p).max_ms
    1.8
    """
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text())
    except FileNotFoundError:
        raise ToolkitInputError(f"margin spec file not found: {p}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ToolkitInputError(f"cannot read margin spec {p}: {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ToolkitInputError(f"{p}: invalid TOML: {exc}") from None
    if "spec" in data:
        extra = [k for k in data if k != "spec"]
        if extra:
            raise ToolkitInputError(f"{p}: unknown key {extra[0]!r} outside [spec]")
        data = data["spec"]
        if not isinstance(data, dict):
            raise ToolkitInputError(f"{p}: [spec] must be a table")
    for key, value in data.items():
        if isinstance(value, str) and value.lower() in ("inf", "nan", "-inf"):
            raise ToolkitInputError(f"{p}: {key} must be finite, got {value!r}")
    return MarginSpec.from_mapping(data, source=str(p))


@dataclass(frozen=True)
class SpecCheck:
    """Result of :func:`spec_violations`: per-loop pass and per-constraint failures.

    Attributes
    ----------
    passed : ndarray of bool, shape (N, M)
    failures : dict of str to ndarray of bool, shape (N, M)
        ``failures[name]`` is True where constraint ``name`` (see :data:`CONSTRAINTS`) fails.
    """

    passed: np.ndarray
    failures: dict[str, np.ndarray]

    def failing(self, index: Any) -> list[str]:
        """Names of the constraints that fail at ``index``.

        >>> c = SpecCheck(np.array([False]), {"ms": np.array([True]), "torque": np.array([False])})
        >>> c.failing(0)
        ['ms']
        """
        return [k for k, v in self.failures.items() if bool(np.asarray(v)[index])]

    def counts(self) -> dict[str, int]:
        """How many loops fail each constraint."""
        return {k: int(np.count_nonzero(v)) for k, v in self.failures.items()}


def spec_violations(
    margins: Margins,
    gains: np.ndarray,
    spec: MarginSpec,
    torque_limit: float,
    *,
    peak_torque: np.ndarray | None = None,
    tol: float = 0.0,
) -> SpecCheck:
    """Compare margins of ``N`` candidates x ``M`` plants with the spec.

    Parameters
    ----------
    margins : Margins
        Shape ``(N, M)`` (or ``(N,)`` for one plant each).
    gains : ndarray, shape (N, 3)
        The candidates (for the torque check).
    spec : MarginSpec
    torque_limit : float
        Actuator limit of the group (``spec.torque_limit`` overrides it when set).
    peak_torque : ndarray, optional
        Peak step torques from :func:`step_peak_torque`, broadcastable to the margins' shape;
        default: the first-sample torque ``(Kp + Ki dt) r`` (a lower bound of the peak).
    tol : float
        Relative tolerance granted on every bound (0: exact).

    Returns
    -------
    SpecCheck

    Examples
    --------
    >>> from toolkit.margins import TransferFunctionLoops, margins
    >>> m = margins(TransferFunctionLoops([[1.0]], [[1.0, 0.0]]))          # L = 1/s
    >>> c = spec_violations(m[None], np.array([[1.0, 0.0, 0.0]]), MarginSpec(), 2.7)
    >>> c.failing((0, 0))
    ['bandwidth']
    """
    g = np.atleast_2d(np.asarray(gains, dtype=float))
    shape = np.shape(margins.stable)
    lim = spec.limit_for(torque_limit)
    if peak_torque is None:
        dt = margins.dt or 0.0
        peak_torque = (g[:, 0] + g[:, 1] * dt) * spec.step_size_rad
        peak_torque = peak_torque.reshape((-1,) + (1,) * (len(shape) - 1))
    peak = np.broadcast_to(np.asarray(peak_torque, dtype=float), shape)
    lo, hi = 1.0 - tol, 1.0 + tol
    gm = np.abs(np.nan_to_num(np.asarray(margins.gain_margin_db, float), nan=np.inf))
    pm = np.nan_to_num(np.asarray(margins.phase_margin_deg, float), nan=-np.inf)
    dm = np.nan_to_num(np.asarray(margins.delay_margin_s, float), nan=-np.inf)
    ms = np.nan_to_num(np.asarray(margins.ms, float), nan=np.inf)
    wc = np.nan_to_num(np.asarray(margins.gain_crossover_rad_s, float), nan=0.0)
    stable = np.asarray(margins.stable, bool)
    failures = {
        "stable": ~stable,
        "gain_margin": gm < spec.min_gain_margin_db * lo,
        "phase_margin": pm < spec.min_phase_margin_deg * lo,
        "ms": ms > spec.max_ms * hi,
        "delay_margin": dm < spec.min_delay_margin_s * lo,
        "bandwidth": wc < spec.min_bandwidth_rad_s * lo,
        "torque": ~(peak <= lim * hi),
    }
    failed = np.zeros(shape, bool)
    for v in failures.values():
        failed |= v
    return SpecCheck(~failed, failures)


def step_peak_torque(
    gains: np.ndarray,
    family: PlantFamily,
    step_size_rad: float,
    config: PIDConfig | None = None,
    *,
    horizon_s: float = 0.2,
    plant_polynomials: tuple[np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """Peak ``|u|`` of the computed torque after a reference step, for ``N`` x ``M`` loops.

    Simulates the linear closed loop ``U/R`` of the module docstring (no saturation) for
    ``horizon_s`` with the law's reference path, :func:`toolkit.pid_ss.reference_step` (the
    one :func:`toolkit.views.responses.step_response` draws); loops that diverge report
    ``inf``.

    Parameters
    ----------
    gains : ndarray, shape (N, 3)
    family : PlantFamily
    step_size_rad : float
    config : PIDConfig, optional
        Defaults to the family's sample time, 200 Hz filter, one sample of delay.
    horizon_s : float
    plant_polynomials : (num (M, 3), den (M, 3)), optional
        Precomputed ZOH polynomials of the family (saves the discretisation).

    Returns
    -------
    ndarray, shape (N, M)

    Examples
    --------
    >>> from toolkit.plants import JointPlant
    >>> fam = PlantFamily("g", (JointPlant("g", "j", "op", 1e-3, 0.0, 2e-3, 0.0, 1e-3),), 1e-3)
    >>> round(float(step_peak_torque(np.array([[3.0, 0.0, 0.3]]), fam, 0.1)[0, 0]), 6)
    0.3
    """
    cfg = config or PIDConfig(dt=family.dt)
    pn, pd = plant_polynomials if plant_polynomials is not None else joint_plant_arrays(family)
    n_steps = max(round(horizon_s / cfg.dt), 1)
    # The computed torque u_k over the horizon is the applied one, u_{k-d}, d samples later
    # (the first d applied torques are exactly 0 and do not change the peak).
    n_applied = n_steps + cfg.delay_samples
    _, peak = reference_step(gains, pn, pd, cfg, n_applied, step_size_rad, peak=True)
    return peak
