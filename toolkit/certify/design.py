"""Stage 4: margin-optimal fixed PID gains, and :func:`certify` for a whole robot (CasADi + IPOPT).

:func:`design_fixed_gains` is the Astrom-Hagglund robust design (MIGO): maximise the integral
gain ``Ki`` (equivalently, minimise the IAE bound ``1/Ki`` for a load step) subject to the
whole :class:`~toolkit.certify.MarginSpec` on *every* plant of the family. A vectorised grid over
the torque-feasible gains finds verified starting points; IPOPT then maximises ``Ki`` under
the Ms circle ``|1 + L| >= 1/Ms`` on a frequency grid (``L`` written in CasADi from the exact
discrete law of :mod:`toolkit.pid` and the ZOH plant polynomials), the bandwidth and the
torque bound; the margin engine verifies each result against the full spec.

:func:`~toolkit.certify.box.certify_gain_box` (:mod:`toolkit.certify.box`) then grows the
largest verified box around them; the CasADi form of the loop is :mod:`toolkit.certify.casadi_loop`.

:func:`certify` runs both for every joint group of a robot and returns the
:class:`~toolkit.certify.gainset.GainSet` (JSON I/O in :mod:`toolkit.certify.gainset`).
"""

from __future__ import annotations

import datetime
import itertools
import math
import time
from collections.abc import Callable, Sequence
from typing import Any

import casadi as ca
import numpy as np

from toolkit._provenance import __version__, dependency_versions
from toolkit.certify.box import _gain_scale, certify_gain_box
from toolkit.certify.casadi_loop import _loop_terms
from toolkit.certify.checker import FamilyChecker
from toolkit.certify.gainset import GainSet
from toolkit.certify.spec import MarginSpec
from toolkit.errors import ToolkitInputError
from toolkit.pid import PIDConfig
from toolkit.plants import PlantFamilies, PlantFamily, linearize
from toolkit.robot_spec import DesignScales, default_design
from toolkit.robots import Robot

__all__ = [
    "certify",
    "certify_gain_box",
    "design_fixed_gains",
]  # certify_gain_box lives in toolkit.certify.box; re-exported as before

_GAIN_NAMES = ("kp", "ki", "kd")


def certify(
    robot: Robot,
    spec: MarginSpec | None = None,
    families: PlantFamilies | None = None,
    *,
    groups: Sequence[str] | None = None,
    samples: int = 2000,
    seed: int = 0,
    adversarial_starts: int = 8,
    command: str | None = None,
    progress: Callable[[str], None] | None = None,
) -> GainSet:
    """Stage 4: margin-optimal gains and a certified box per joint group -> :class:`GainSet`.

    Parameters
    ----------
    robot : Robot
    spec : MarginSpec, optional
        Default :class:`MarginSpec` (GM 6 dB, PM 45 deg, Ms 2, DM 2 ms, 10 rad/s, torque).
    families : PlantFamilies, optional
        Default ``linearize(robot)``; its hash is stored in the gain set.
    groups : sequence of str, optional
        Certify only these groups (default: all).
    samples : int
        Dense verification samples per box (grid of 125 plus random points).
    seed : int
        Seed of the random samples.
    adversarial_starts : int
        Starts of the adversarial IPOPT search for the largest ``|S|`` in each box.
    command : str, optional
        The command line recorded in the provenance.
    progress : callable, optional
        Called with a message as each group starts (the CLI prints it).

    Raises
    ------
    ToolkitInputError
        An unknown group, or a spec no gains meet (names the group and the best Ms).

    Examples
    --------
    >>> from toolkit.plants import LinearizationConfig, linearize
    >>> from toolkit.robots import load_robot
    >>> robot = load_robot("solo12")
    >>> fams = linearize(robot, LinearizationConfig(gait_samples=1, payload_fractions=()))
    >>> gs = certify(robot, families=fams, groups=["KFE"], samples=150, adversarial_starts=1)
    >>> gs.groups, gs.contains({"KFE": gs.nominal["KFE"]})
    (('KFE',), True)
    """
    t0 = time.perf_counter()
    spec = spec or MarginSpec()
    families = families if families is not None else linearize(robot)
    chosen = tuple(groups) if groups else tuple(families)
    for g in chosen:
        if g not in families:
            raise ToolkitInputError(
                f"unknown group {g!r} for {robot.name}; known: {', '.join(families)}"
            )
    bounds, nominal, evidence = {}, {}, {}
    for g in chosen:
        if progress is not None:
            progress(f"certifying {g} ({len(families[g])} plants)")
        limit = spec.limit_for(float(robot.actuators[g].torque_limit))
        g0 = design_fixed_gains(
            families[g], spec, torque_limit=limit, design=robot.design,
        )  # fmt: skip
        lo, hi, ev = certify_gain_box(
            families[g], spec, g0, torque_limit=limit, samples=samples, seed=seed,
            adversarial_starts=adversarial_starts, design=robot.design,
        )  # fmt: skip
        bounds[g], nominal[g], evidence[g] = (lo, hi), g0, ev

    return GainSet(
        robot=robot.name,
        groups=chosen,
        bounds=bounds,
        nominal=nominal,
        hand_tuned={g: np.array(robot.design.hand_tuned) for g in chosen},
        spec=spec,
        plant_hash=families.hash(),
        evidence=evidence,
        provenance={
            "toolkit_version": __version__,
            "versions": dependency_versions(),
            "command": command or "toolkit.certify.certify",
            "seed": seed,
            "samples": samples,
            "adversarial_starts": adversarial_starts,
            "created_utc": datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
            "seconds": round(time.perf_counter() - t0, 1),
        },
    )


def design_fixed_gains(
    family: PlantFamily,
    spec: MarginSpec,
    config: PIDConfig | None = None,
    *,
    torque_limit: float | None = None,
    starts: int = 4,
    grid_points: int = 40,
    grid: tuple[int, int, int] = (14, 6, 14),
    design: DesignScales | None = None,
) -> np.ndarray:
    """Margin-optimal fixed ``(Kp, Ki, Kd)`` for a family: maximise ``Ki`` within the spec.

    The Astrom-Hagglund robust design (MIGO): the integral gain is the load-disturbance
    rejection (the IAE of a load step is ``1 / Ki`` for a well-damped loop), maximised subject
    to the whole spec on every plant. Steps:

    1. a vectorised grid over the torque-feasible gain cube, checked by the margin engine
       (this also finds the feasible region when ``Ki`` must be 0);
    2. IPOPT from the ``starts`` best verified grid points: maximise ``Ki`` subject to the Ms
       circle on a frequency grid for every plant, the bandwidth and the torque bound;
    3. each IPOPT result is verified by the margin engine against the full spec; one that
       fails is walked back towards its verified start (bisection on the segment).

    The best verified point wins (largest ``Ki``, then smallest worst-case ``Ms``).

    Parameters
    ----------
    family : PlantFamily
    spec : MarginSpec
    config : PIDConfig, optional
    torque_limit : float, optional
        Actuator limit (default: ``spec.torque_limit``, else 2.7 N m).
    starts : int
        IPOPT starts from the best grid points.
    grid_points : int
        Log-spaced design frequencies up to Nyquist for the IPOPT constraints.
    grid : (int, int, int)
        Grid points along Kp, Ki, Kd.
    design : DesignScales, optional
        The robot's grid scales and hand-tuned gains (``robots.toml`` ``[design]``; default
        Solo12's): Kp up to the torque bound ``Kp_max``, Kd up to ``kd_time * Kp_max``, Ki
        up to ``0.2 * ki_rate * Kp_max``; the hand-tuned gains join the grid.

    Returns
    -------
    ndarray, shape (3,)
        Gains verified by the margin engine to meet the spec on every plant.

    Raises
    ------
    ToolkitInputError
        ``"no gains meet the spec for group G: best Ms x > y"`` when nothing verifies.

    Examples
    --------
    >>> from toolkit.plants import JointPlant
    >>> fam = PlantFamily("g", (JointPlant("g", "j", "op", 1e-3, 0.0, 2e-3, 0.0, 1e-3),), 1e-3)
    >>> g = design_fixed_gains(fam, MarginSpec(), starts=2, grid=(6, 3, 6))
    >>> bool(FamilyChecker(fam, MarginSpec(), 2.7).passes(g)[0])
    True
    """
    limit = float(torque_limit if torque_limit is not None else spec.limit_for(2.7))
    checker = FamilyChecker(family, spec, limit, config)
    cfg = checker.config
    scale = _gain_scale(limit, spec, design)
    # 1. Grid: Kp up to the torque bound, Ki log-spaced (plus 0), Kd up to kd_time Kp_max.
    kp = np.linspace(0.02, 1.0, grid[0]) * scale[0]
    ki = np.concatenate([[0.0], np.geomspace(1e-3, 0.2, max(grid[1] - 1, 1)) * scale[1]])
    kd = np.linspace(0.01, 1.0, grid[2]) * scale[2]
    pool = np.array(list(itertools.product(kp, ki[: grid[1]], kd)))
    hand = (design or default_design()).hand_tuned
    pool = np.vstack([pool, np.array(hand)])
    chk, m, _ = checker.check(pool)
    ok = chk.passed.all(axis=-1)
    if not ok.any():
        ms = np.where(m.stable.all(axis=-1), m.ms.max(axis=-1), np.inf)
        counts = chk.counts()
        worst = max(counts, key=counts.__getitem__)
        best = float(np.nanmin(ms))
        raise ToolkitInputError(
            f"no gains meet the spec for group {family.group}: best Ms {best:.3g} > "
            f"{spec.max_ms:g} (most violated: {worst})"
            if best > spec.max_ms
            else f"no gains meet the spec for group {family.group}: best Ms {best:.3g}, "
            f"but {worst} fails for every candidate tried (most violated: {worst})"
        )
    feasible = pool[ok]
    worst_ms = m.ms[ok].max(axis=-1)
    order = np.lexsort((worst_ms, -feasible[:, 1]))  # largest Ki, then smallest Ms
    verified: list[tuple[np.ndarray, float]] = [
        (feasible[i], worst_ms[i]) for i in order[: max(starts, 1)]
    ]
    # 2. IPOPT from the best verified grid points; 3. verify and walk back if needed.
    omega = np.logspace(0.0, math.log10(0.999 * math.pi / cfg.dt), grid_points)
    terms = _loop_terms(checker, omega)
    t_bw = _loop_terms(checker, np.array([max(spec.min_bandwidth_rad_s, 1e-3)]))
    solver = _migo_solver(terms, t_bw, scale, spec, cfg.dt, limit)
    for x_start, _ in list(verified)[:starts]:
        try:
            sol = solver(x0=x_start / scale, lbx=0.0, ubx=[1.0, 0.2, 2.0], lbg=-np.inf, ubg=0.0)
        except RuntimeError:
            continue
        x_opt = np.clip(np.asarray(sol["x"]).ravel(), 0, None) * scale
        walked = _walk_back(checker, x_start, x_opt)
        if walked is not None:
            verified.append(walked)
    gains, _ = max(verified, key=lambda v: (round(float(v[0][1]), 9), -float(v[1])))
    return np.asarray(gains, dtype=float)


def _walk_back(
    checker: FamilyChecker, start: np.ndarray, target: np.ndarray, steps: int = 8
) -> tuple[np.ndarray, float] | None:
    """The verified point nearest ``target`` on the segment from the verified ``start``."""
    ts = np.linspace(0.0, 1.0, 9)[1:]
    pts = start + ts[:, None] * (target - start)
    chk, m, _ = checker.check(pts)
    ok = chk.passed.all(axis=-1)
    if not ok.any():
        return None
    i = int(np.max(np.nonzero(ok)[0]))
    return pts[i], float(m.ms[i].max())


def _migo_solver(
    terms: np.ndarray,
    t_bw: np.ndarray,
    scale: np.ndarray,
    spec: MarginSpec,
    dt: float,
    limit: float,
) -> Any:
    """IPOPT: maximise ``Ki`` s.t. ``|1 + L| >= 1/Ms`` on the grid, bandwidth and torque."""
    x = ca.SX.sym("x", 3)
    g = x * ca.DM(scale)
    re = ca.DM(terms.real.T) @ g
    im = ca.DM(terms.imag.T) @ g
    cons = [1.0 / spec.max_ms**2 - ((1 + re) ** 2 + im**2)]
    if spec.min_bandwidth_rad_s > 0:
        rb, ib = ca.DM(t_bw.real.T) @ g, ca.DM(t_bw.imag.T) @ g
        cons.append(1.0 - (rb**2 + ib**2))
    cons.append(ca.reshape((g[0] + g[1] * dt) * spec.step_size_rad / limit - 1.0, 1, 1))
    nlp = {"x": x, "f": -x[1], "g": ca.vertcat(*cons)}
    opts: dict[str, Any] = {
        "ipopt.print_level": 0,
        "print_time": 0,
        "ipopt.max_iter": 80,
        "ipopt.sb": "yes",
    }
    return ca.nlpsol("migo", "ipopt", nlp, opts)
