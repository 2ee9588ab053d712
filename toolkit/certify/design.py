"""Stage 4: margin-optimal fixed PID gains and certified gain boxes (CasADi + IPOPT).

:func:`design_fixed_gains` is the Astrom-Hagglund robust design (MIGO): maximise the integral
gain ``Ki`` (equivalently, minimise the IAE bound ``1/Ki`` for a load step) subject to the
whole :class:`~toolkit.certify.MarginSpec` on *every* plant of the family. A vectorised grid over
the torque-feasible gains finds verified starting points; IPOPT then maximises ``Ki`` under
the Ms circle ``|1 + L| >= 1/Ms`` on a frequency grid (``L`` written in CasADi from the exact
discrete law of :mod:`toolkit.pid` and the ZOH plant polynomials), the bandwidth and the
torque bound; the margin engine verifies each result against the full spec.

:func:`certify_gain_box` grows an axis-aligned ``(Kp, Ki, Kd)`` box from the nominal gains,
face by face (each added slab checked on its grid and random points), then verifies it with
``samples`` dense points x all plants through the margin engine and an adversarial CasADi
search for the point of the box (and frequency) nearest ``-1``, i.e. the largest ``|S|``.
Because ``|1 + L|`` stays away from 0 over a connected box, no closed-loop pole crosses the
unit circle inside it, so stability at the sampled points extends to the whole box (Nyquist
continuity). Anything failing shrinks the box towards the nominal gains and repeats.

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

from toolkit._provenance import __version__
from toolkit.certify.checker import FamilyChecker, box_points
from toolkit.certify.gainset import HAND_TUNED, GainSet
from toolkit.certify.spec import MarginSpec, SpecCheck
from toolkit.errors import ToolkitInputError
from toolkit.margins import Margins
from toolkit.pid import PIDConfig, pid_frequency_response
from toolkit.plants import PlantFamilies, PlantFamily, linearize
from toolkit.robots import Robot

__all__ = [
    "certify",
    "certify_gain_box",
    "design_fixed_gains",
]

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
        g0 = design_fixed_gains(families[g], spec, torque_limit=limit)
        lo, hi, ev = certify_gain_box(
            families[g], spec, g0, torque_limit=limit, samples=samples, seed=seed,
            adversarial_starts=adversarial_starts,
        )  # fmt: skip
        bounds[g], nominal[g], evidence[g] = (lo, hi), g0, ev

    return GainSet(
        robot=robot.name,
        groups=chosen,
        bounds=bounds,
        nominal=nominal,
        hand_tuned={g: np.array(HAND_TUNED) for g in chosen},
        spec=spec,
        plant_hash=families.hash(),
        evidence=evidence,
        provenance={
            "toolkit_version": __version__,
            "command": command or "toolkit.certify.certify",
            "seed": seed,
            "samples": samples,
            "adversarial_starts": adversarial_starts,
            "created_utc": datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
            "seconds": round(time.perf_counter() - t0, 1),
        },
    )


# ------------------------------------------------------------------ CasADi loop expressions


def _loop_terms(checker: FamilyChecker, omega: np.ndarray) -> np.ndarray:
    """Complex ``A[k] (M*G,)`` with ``L = kp A0 + ki A1 + kd A2`` on the grid."""
    eye = np.eye(3)
    c = pid_frequency_response(eye, omega, checker.config)  # (3, G)
    z = np.exp(1j * omega * checker.config.dt)
    powers = z[None, :] ** np.arange(2, -1, -1)[:, None]
    p = (checker.plant_num @ powers) / (checker.plant_den @ powers)  # (M, G)
    return (c[:, None, :] * p[None]).reshape(3, -1)


def _symbolic_loop(
    g: Any, w: Any, num: np.ndarray, den: np.ndarray, cfg: PIDConfig
) -> tuple[Any, Any]:
    """``(Re L, Im L)`` of the discrete loop as CasADi expressions of gains and frequency."""
    dt, a, d = cfg.dt, cfg.filter_pole, cfg.delay_samples
    th = w * dt

    # CasADi expressions are Any: their operators are untyped in casadi's stubs
    def zp(k: float) -> tuple[Any, Any]:  # z**k as (re, im)
        return (ca.cos(k * th), ca.sin(k * th))

    def mul(x: tuple[Any, Any], y: tuple[Any, Any]) -> tuple[Any, Any]:
        return (x[0] * y[0] - x[1] * y[1], x[0] * y[1] + x[1] * y[0])

    def div(x: tuple[Any, Any], y: tuple[Any, Any]) -> tuple[Any, Any]:
        n = y[0] ** 2 + y[1] ** 2
        return ((x[0] * y[0] + x[1] * y[1]) / n, (x[1] * y[0] - x[0] * y[1]) / n)

    z1, z2 = zp(1), zp(2)
    zm1 = (z1[0] - 1.0, z1[1])
    integ = div((dt * z1[0], dt * z1[1]), zm1)
    deriv = div(((1 - a) * zm1[0] / dt, (1 - a) * zm1[1] / dt), (z1[0] - a, z1[1]))
    c = (g[0] + g[1] * integ[0] + g[2] * deriv[0], g[1] * integ[1] + g[2] * deriv[1])
    c = mul(c, zp(-d))
    pn = (num[0] * z2[0] + num[1] * z1[0] + num[2], num[0] * z2[1] + num[1] * z1[1])
    pd = (den[0] * z2[0] + den[1] * z1[0] + den[2], den[0] * z2[1] + den[1] * z1[1])
    return mul(c, div(pn, pd))


def _gain_scale(family: PlantFamily, limit: float, spec: MarginSpec) -> np.ndarray:
    kp_max = limit / spec.step_size_rad
    return np.array([kp_max, 50.0 * kp_max, 0.05 * kp_max])


def design_fixed_gains(
    family: PlantFamily,
    spec: MarginSpec,
    config: PIDConfig | None = None,
    *,
    torque_limit: float | None = None,
    starts: int = 4,
    grid_points: int = 40,
    grid: tuple[int, int, int] = (14, 6, 14),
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
    scale = _gain_scale(family, limit, spec)
    # 1. Grid: Kp up to the torque bound, Ki log-spaced (plus 0), Kd up to 0.05 Kp_max s.
    kp = np.linspace(0.02, 1.0, grid[0]) * scale[0]
    ki = np.concatenate([[0.0], np.geomspace(1e-3, 0.2, max(grid[1] - 1, 1)) * scale[1]])
    kd = np.linspace(0.01, 1.0, grid[2]) * scale[2]
    pool = np.array(list(itertools.product(kp, ki[: grid[1]], kd)))
    pool = np.vstack([pool, np.array(HAND_TUNED)])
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


# ------------------------------------------------------------------ certified box


def certify_gain_box(
    family: PlantFamily,
    spec: MarginSpec,
    nominal: np.ndarray,
    config: PIDConfig | None = None,
    *,
    torque_limit: float | None = None,
    samples: int = 2000,
    seed: int = 0,
    adversarial_starts: int = 8,
) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    """Largest verified axis-aligned box of gains around ``nominal``.

    Returns
    -------
    lower, upper : ndarray, shape (3,)
    evidence : dict
        Samples, evaluations, the worst margins found in the box and where (gains, plant),
        the adversarial search's worst ``|S|`` and point, shrink rounds, seconds.

    Examples
    --------
    >>> from toolkit.plants import JointPlant
    >>> fam = PlantFamily("g", (JointPlant("g", "j", "op", 1e-3, 0.0, 2e-3, 0.0, 1e-3),), 1e-3)
    >>> g0 = design_fixed_gains(fam, MarginSpec(), starts=2)
    >>> lo, hi, ev = certify_gain_box(fam, MarginSpec(), g0, samples=50, adversarial_starts=2)
    >>> bool(np.all(lo <= g0) and np.all(g0 <= hi)), ev["passed"]
    (True, True)
    """
    t0 = time.perf_counter()
    limit = float(torque_limit if torque_limit is not None else spec.limit_for(2.7))
    checker = FamilyChecker(family, spec, limit, config)
    g0 = np.asarray(nominal, dtype=float)
    if not checker.passes(g0)[0]:
        chk, _, _ = checker.check(g0)
        raise ToolkitInputError(
            f"nominal gains {g0.tolist()} do not meet the spec for group {family.group} "
            f"({', '.join(k for k, v in chk.counts().items() if v)})"
        )
    rng = np.random.default_rng(seed)
    scale = _gain_scale(family, limit, spec)
    lo, hi = _grow_box(checker, g0, scale, rng)
    lam, rounds = 1.0, 0
    while True:
        rounds += 1
        pts = box_points(lo, hi, samples - 125, rng, levels=5)
        chk, m, peak = checker.check(pts)
        adv = _adversarial(checker, lo, hi, pts, m, adversarial_starts)
        adv_ok = bool(checker.passes(adv["points"]).all()) if len(adv["points"]) else True
        passed = bool(chk.passed.all()) and adv_ok and adv["min_abs_1_plus_l"] >= 1 / spec.max_ms
        if passed or rounds >= 8:
            break
        lam *= 0.8  # shrink towards the nominal gains, which verified
        lo, hi = g0 - 0.8 * (g0 - lo), g0 + 0.8 * (hi - g0)
    evidence = _evidence(family, pts, chk, m, peak, adv, lo, hi)
    evidence.update(
        passed=passed,
        shrink_rounds=rounds,
        scale_factor=float(lam),
        evaluations=int(checker.evaluations),
        seconds=round(time.perf_counter() - t0, 3),
    )
    if not passed:
        raise ToolkitInputError(f"could not certify a gain box for group {family.group}")
    return lo, hi, evidence


def _grow_box(
    checker: FamilyChecker,
    g0: np.ndarray,
    scale: np.ndarray,
    rng: np.random.Generator,
    steps: Sequence[float] = (0.01, 0.03, 0.1, 0.3, 1.0),
    bisections: int = 5,
) -> tuple[np.ndarray, np.ndarray]:
    """Grow the six faces of a box from the point ``g0`` in turn, as far as the spec holds.

    Faces advance round-robin with a per-round cap (in units of the gain scale) that widens
    each round, so that no one axis takes all the room. A face move is accepted when the slab
    it adds passes on its corners, edges, faces and random interior points.
    """
    lo, hi = g0.copy(), g0.copy()
    top = np.array([1.0, 0.2, 1.0]) * scale  # beyond the torque bound nothing passes anyway
    for cap in steps:
        # Kp and Kd faces first: Ki is the design objective, already at its verified maximum.
        for side, i in ((0, 0), (1, 0), (0, 2), (1, 2), (0, 1), (1, 1)):
            cur = lo[i] if side == 0 else hi[i]
            if side == 0:
                limit = max(cur - cap * scale[i], 0.0)
            else:
                limit = max(min(cur + cap * scale[i], top[i]), cur)
            if limit == cur:
                continue

            def slab_ok(v: float, i: int = i, side: int = side, cur: float = cur) -> bool:
                slo, shi = lo.copy(), hi.copy()
                slo[i], shi[i] = (v, cur) if side == 0 else (cur, v)
                return bool(checker.passes(box_points(slo, shi, 24, rng)).all())

            if slab_ok(limit):
                best = limit
            else:
                good, bad = cur, limit
                for _ in range(bisections):
                    mid = 0.5 * (good + bad)
                    good, bad = (mid, bad) if slab_ok(mid) else (good, mid)
                best = good
            if side == 0:
                lo[i] = best
            else:
                hi[i] = best
    return lo, hi


def _adversarial(
    checker: FamilyChecker,
    lo: np.ndarray,
    hi: np.ndarray,
    pts: np.ndarray,
    m: Margins,
    starts: int,
) -> dict[str, Any]:
    """Minimise ``|1 + L|`` over the box and frequency, from the worst sampled points."""
    fam, cfg = checker.family, checker.config
    ms = np.where(np.isfinite(m.ms), m.ms, -np.inf)
    order = np.argsort(ms.ravel())[::-1][:starts]
    g = ca.SX.sym("g", 3)
    w = ca.SX.sym("w")
    span = np.maximum(hi - lo, 1e-12)
    x = ca.vertcat(g, w)
    w_top = 0.999 * math.pi / cfg.dt
    best: dict[str, Any] = {
        "min_abs_1_plus_l": math.inf,
        "gains": None,
        "plant": None,
        "omega": None,
    }
    found = []
    for flat in order:
        cand, plant = divmod(int(flat), len(fam))
        re, im = _symbolic_loop(g, w, checker.plant_num[plant], checker.plant_den[plant], cfg)
        f = (1 + re) ** 2 + im**2
        # Solve in scaled variables: y = ((g - lo)/span, ln w).
        y = ca.SX.sym("y", 4)
        gy = ca.DM(lo) + y[:3] * ca.DM(span)
        fy = ca.substitute(f, x, ca.vertcat(gy, ca.exp(y[3])))
        nlp = {"x": y, "f": fy}
        opts: dict[str, Any] = {
            "ipopt.print_level": 0,
            "print_time": 0,
            "ipopt.max_iter": 100,
            "ipopt.sb": "yes",
        }
        solver = ca.nlpsol("adv", "ipopt", nlp, opts)
        w0 = m.ms_frequency_rad_s.ravel()[flat]
        w0 = float(w0) if np.isfinite(w0) and w0 > 0 else 100.0
        y0 = np.concatenate([(pts[cand] - lo) / span, [math.log(min(w0, w_top))]])
        try:
            sol = solver(x0=y0, lbx=[0, 0, 0, math.log(0.1)], ubx=[1, 1, 1, math.log(w_top)])
        except RuntimeError:
            continue
        yv = np.asarray(sol["x"]).ravel()
        val = math.sqrt(max(float(sol["f"]), 0.0))
        gv = lo + np.clip(yv[:3], 0, 1) * span
        found.append(gv)
        if val < best["min_abs_1_plus_l"]:
            best = {
                "min_abs_1_plus_l": val,
                "gains": gv.tolist(),
                "plant": fam.labels[plant],
                "omega": float(math.exp(yv[3])),
            }
    best["worst_ms"] = 1.0 / best["min_abs_1_plus_l"] if best["min_abs_1_plus_l"] else math.inf
    best["starts"] = len(order)
    best["points"] = np.array(found).reshape(-1, 3)
    return best


def _evidence(
    fam: PlantFamily,
    pts: np.ndarray,
    chk: SpecCheck,
    m: Margins,
    peak: np.ndarray,
    adv: dict[str, Any],
    lo: np.ndarray,
    hi: np.ndarray,
) -> dict[str, Any]:
    def where(
        arr: np.ndarray,
        fn: Callable[..., Any],
        key: Callable[[np.ndarray], np.ndarray] | None = None,
    ) -> dict[str, Any]:
        # ``key`` ranks (e.g. |GM|: a gain-reduction margin is as close to instability as an
        # increase margin of the same size); ``value`` is reported signed.
        rank = arr if key is None else key(arr)
        flat = int(fn(np.nan_to_num(rank, nan=np.inf if fn is np.argmin else -np.inf)))
        c, p = divmod(flat, len(fam))
        return {"value": float(arr.ravel()[flat]), "gains": pts[c].tolist(), "plant": fam.labels[p]}

    wc = np.nan_to_num(m.gain_crossover_rad_s, nan=0.0)
    return {
        "samples": int(pts.shape[0]),
        "plants": len(fam),
        "candidate_plant_evaluations": int(pts.shape[0] * len(fam)),
        "failures": chk.counts(),
        "worst": {
            "gain_margin_db": where(m.gain_margin_db, np.argmin, np.abs),
            "phase_margin_deg": where(m.phase_margin_deg, np.argmin),
            "delay_margin_s": where(m.delay_margin_s, np.argmin),
            "ms": where(m.ms, np.argmax),
            "mt": where(m.mt, np.argmax),
            "gain_crossover_rad_s": where(wc, np.argmin),
            "peak_step_torque_nm": where(peak, np.argmax),
        },
        "adversarial": {k: v for k, v in adv.items() if k != "points"},
    }
