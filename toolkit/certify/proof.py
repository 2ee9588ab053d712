"""What :func:`~toolkit.certify.gainset.load_gain_set` re-checks: the boxes and their proof.

Two checks, both run on the file's own numbers, trusting nothing the certifier printed:

- :func:`verify_boxes`: the margin spec on the corners, edge and face centres and random
  points of every box, over the whole plant family (the margin certificate);
- :func:`check_switching`: the switched-system certificate of every group
  (:class:`~toolkit.certify.lmi.SwitchingCertificate`, stored by :func:`certificate_to_dict`),
  re-verified with numpy eigenvalues by :func:`~toolkit.certify.lmi.verify_certificate` at
  its relative tolerance :data:`~toolkit.certify.lmi.VERIFY_TOL`; its boxes must be exactly
  the set's phase boxes (a scheduled set) or its common box in both phases, the common box of
  a scheduled set must lie in both phase boxes (so the phase certificate covers it too), its
  plants must be every plant of its phase in the robot's family (no more, no fewer), its law
  the toolkit's discrete PID at the family's period, and the worst growth the falsifier
  recorded may not exceed the proven rate.

cvxpy is not needed: :mod:`toolkit.certify.lmi` is imported only when a file carries a proof.

Examples
--------
>>> from toolkit.certify.lmi import certify_switching
>>> from toolkit.plants import JointPlant, PlantFamily
>>> fam = PlantFamily("KFE", (JointPlant("KFE", "j", "swing", 0.002, 0.12, 2e-3, 0.0,
...                                      0.001),), dt=0.001)
>>> cert = certify_switching(fam, {"swing": ((3.0, 1.0, 0.3), (3.2, 1.2, 0.32))})
>>> doc = certificate_to_dict(cert)
>>> back = certificate_from_dict(doc, "f.json")
>>> back.rho == cert.rho, doc["switching"]["gains"]
(True, 'arbitrary in the box at every sample')
"""

from __future__ import annotations

import dataclasses
import functools
import time
from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from toolkit._io import plain_json
from toolkit.certify.checker import FamilyChecker, box_points
from toolkit.errors import ToolkitInputError
from toolkit.pid import PIDConfig
from toolkit.plants import PHASES, PlantFamilies, PlantFamily, same_plant_parameters

if TYPE_CHECKING:  # lmi imports cvxpy: loaded only when a file carries a proof
    from toolkit.certify.gainset import GainSet
    from toolkit.certify.lmi import SwitchingCertificate

__all__ = [
    "certificate_from_dict",
    "certificate_to_dict",
    "check_switching",
    "covered_boxes",
    "families_of",
    "switching_gain_set",
    "verify_boxes",
]


def certificate_to_dict(
    cert: SwitchingCertificate, falsified: Mapping[str, Any] | None = None
) -> dict[str, Any]:
    """The JSON form of a certificate (floats exact: JSON keeps every double's digits).

    ``falsified``: the adversarial search's record (``worst_growth_per_sample`` and the worst
    sequence of each search), stored beside the proof.
    """
    from toolkit.certify.lmi import VERIFY_TOL

    def box(b: Any) -> dict[str, list[float]]:
        return {"lower": [float(x) for x in b[0]], "upper": [float(x) for x in b[1]]}

    out: dict[str, Any] = {
        "group": cert.group,
        "phases": list(cert.phases),
        "boxes": {ph: box(cert.boxes[ph]) for ph in cert.phases},
        "plants": {
            ph: [
                {"label": p[0], "inertia": p[1], "damping": p[2], "stiffness": p[3]}
                for p in cert.plants[ph]
            ]
            for ph in cert.phases
        },
        "law": {
            "dt": cert.config.dt,
            "derivative_cutoff_hz": cert.config.derivative_cutoff_hz,
            "delay_samples": cert.config.delay_samples,
        },
        "decay_rate_per_sample": float(cert.rho),
        "cycle_factor": float(cert.cycle_factor),
        "phase_rho": {ph: np.asarray(cert.phase_rho[ph]).tolist() for ph in cert.phases},
        "lyapunov": {ph: _shared_matrices(cert.lyapunov[ph]) for ph in cert.phases},
        "switching": plain_json(dict(cert.switching)),
        "solver": cert.solver,
        "solve_seconds": float(cert.solve_seconds),
        "residuals": {ph: np.asarray(r).tolist() for ph, r in cert.residuals.items()},
        "verify_tolerance": VERIFY_TOL,
    }
    if falsified is not None:
        out["falsification"] = plain_json(dict(falsified))
    return out


def certificate_from_dict(data: Mapping[str, Any], source: str) -> SwitchingCertificate:
    """Rebuild a :class:`~toolkit.certify.lmi.SwitchingCertificate` from its JSON form
    (not verified: :func:`check_switching` does that)."""
    from toolkit.certify.lmi import SwitchingCertificate

    try:
        phases = [str(p) for p in data["phases"]]
        if not phases or set(phases) - set(PHASES) or len(set(phases)) != len(phases):
            raise ValueError(f"phases {phases}")
        law = dict(data["law"])
        return SwitchingCertificate(
            group=str(data["group"]),
            boxes={
                ph: (
                    tuple(map(float, data["boxes"][ph]["lower"])),
                    tuple(map(float, data["boxes"][ph]["upper"])),
                )
                for ph in phases
            },
            plants={
                ph: tuple(
                    (
                        str(p["label"]),
                        float(p["inertia"]),
                        float(p["damping"]),
                        float(p["stiffness"]),
                    )
                    for p in data["plants"][ph]
                )
                for ph in phases
            },
            config=PIDConfig(
                dt=float(law["dt"]),
                derivative_cutoff_hz=law["derivative_cutoff_hz"],
                delay_samples=int(law["delay_samples"]),
            ),
            lyapunov={ph: _per_plant(data["lyapunov"][ph]) for ph in phases},
            phase_rho={ph: np.asarray(data["phase_rho"][ph], dtype=float) for ph in phases},
            cycle_factor=float(data["cycle_factor"]),
            rho=float(data["decay_rate_per_sample"]),
            switching=dict(data["switching"]),
            solver=str(data["solver"]),
            solve_seconds=float(data.get("solve_seconds", 0.0)),
            residuals={
                ph: np.asarray(r, dtype=float) for ph, r in dict(data.get("residuals", {})).items()
            },
        )
    except (KeyError, TypeError, ValueError, AttributeError, IndexError) as exc:
        raise ToolkitInputError(f"{source}: malformed switching certificate ({exc!r})") from None


def covered_boxes(gs: GainSet, group: str) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """The boxes a certificate of ``group`` must prove: the phase boxes of a scheduled set,
    else the common box in both phases.

    >>> from toolkit.certify.gainset import GainSet
    >>> gs = GainSet.provisional("solo12", ("A",), lower=(1, 0, 0), upper=(2, 0, 1))
    >>> sorted(covered_boxes(gs, "A"))
    ['stance', 'swing']
    """
    if gs.schedule is not None:
        return {ph: gs.schedule[ph][group] for ph in PHASES}
    return {ph: gs.bounds[group] for ph in PHASES}


def check_switching(gs: GainSet, source: str, families: PlantFamilies | None = None) -> None:
    """Re-verify every group's switching certificate of ``gs`` against the set (see the
    module docstring); ``families`` (the robot's, when the caller has them) also checks the
    plants and the period. One-line ToolkitInputError naming the file and the group."""
    from toolkit.certify.lmi import verify_certificate

    proofs = gs.switching or {}
    for g in gs.groups:
        if g not in proofs:
            raise ToolkitInputError(f"{source}: schema 2 claims a switching certificate, "
                                    f"but group {g} has none")  # fmt: skip
        cert = certificate_from_dict(proofs[g], f"{source}: group {g}")
        where = f"{source}: switching certificate of {g}"
        if cert.group != g:
            raise ToolkitInputError(f"{where} is for group {cert.group!r}")
        want = covered_boxes(gs, g)
        if tuple(cert.phases) != PHASES:
            raise ToolkitInputError(f"{where} covers the phases {list(cert.phases)}, not {PHASES}")
        for ph in PHASES:
            if not all(np.array_equal(np.asarray(c), w)
                       for c, w in zip(cert.boxes[ph], want[ph], strict=True)):  # fmt: skip
                raise ToolkitInputError(
                    f"{where}: the {ph} box of the set {_box(want[ph])} differs from the "
                    f"certified one {_box(cert.boxes[ph])}"
                )
        if gs.schedule is not None:
            lo, hi = gs.bounds[g]
            for ph in PHASES:
                clo, chi = (np.asarray(b) for b in cert.boxes[ph])
                if np.any(lo < clo) or np.any(hi > chi):
                    raise ToolkitInputError(
                        f"{where}: the common box {_box(gs.bounds[g])} leaves the certified "
                        f"{ph} box {_box(cert.boxes[ph])}"
                    )
        if cert.config != PIDConfig(dt=cert.config.dt):
            raise ToolkitInputError(f"{where}: law {cert.config} is not the toolkit's PID")
        if families is not None:
            _check_plants(cert, families, where)
        try:
            verify_certificate(cert)  # one-line error naming the inequality that fails
        except ToolkitInputError as exc:
            raise ToolkitInputError(f"{source}: {exc}") from None
        worst = dict(proofs[g].get("falsification", {})).get("worst_growth_per_sample")
        if worst is None or not float(worst) <= cert.rho * (1 + 1e-9):
            raise ToolkitInputError(
                f"{where}: the falsifier's worst growth {worst!r} is missing or exceeds the "
                f"proven decay rate {cert.rho!r}"
            )


def switching_gain_set(
    gs: GainSet,
    families: PlantFamilies | Mapping[str, PlantFamily],
    *,
    ki_floor: float = 0.2,
    steps: int = 5,
    bisection_steps: int = 4,
    seed: int = 0,
    sweeps: int = 1,
    plants: str = "all",
    progress: Callable[[str], None] | None = None,
) -> GainSet:
    """Shrink every group's boxes of a margin-certified set to where the switching
    certificate holds, embed the certificate and the falsifier's record.

    Per group the boxes it must cover (:func:`covered_boxes`) get a Ki floor of
    ``ki_floor`` times their upper Ki, lowered to the nominal Ki where that is smaller (the
    nominal gains, the env's fallback, stay in every box); then one scale of every box about
    the nominal gains by bisection (:func:`~toolkit.certify.lmi.largest_certified_box`) and,
    for a scheduled set, a larger stance scale by bisection with the swing box held. The
    boxes stay inside the margin-certified ones, so the margin certificate still holds. The
    common box of a scheduled set becomes its intersection with both phase boxes. The
    adversarial search (:func:`~toolkit.certify.falsify.falsify_boxes`) then runs on the
    certified boxes; growth above the proven rate is an error. ``plants`` is passed to
    :func:`~toolkit.certify.lmi.certify_switching` (``"all"``: every plant of the family,
    which :func:`check_switching` requires of a file). The phases proven are those of the trot
    that :class:`~toolkit.plants.PlantFamilies` were sampled along (the robot's own, from
    ``robots.toml``); a plain mapping of families has none and gets
    :func:`~toolkit.certify.lmi.trot_phase_samples`' default (Solo12's trot).

    Raises
    ------
    ToolkitInputError
        No certificate for a group even at its nominal gains (or a nominal Ki of 0), or
        falsified growth above the proven rate.
    """
    from toolkit.certify.falsify import falsify_boxes
    from toolkit.certify.lmi import (
        NoCertificateError,
        certify_switching,
        largest_certified_box,
        trot_phase_samples,
    )

    say = progress or (lambda msg: None)
    # The robot's gait, not Solo12's: Go1 trots at 0.52 s (260-sample phases at 1 kHz).
    trot = families.trot if isinstance(families, PlantFamilies) else None
    schedule = {ph: dict(gs.schedule[ph]) for ph in PHASES} if gs.schedule is not None else None
    bounds, proofs = dict(gs.bounds), {}
    for g in gs.groups:
        start = time.perf_counter()
        fam, nom = families[g], np.asarray(gs.nominal[g], dtype=float)
        phase_samples = None if trot is None else trot_phase_samples(trot, fam.dt)
        margin = covered_boxes(gs, g)
        if nom[1] <= 0.0:
            raise ToolkitInputError(
                f"{g}: nominal Ki is 0, so no Ki floor keeps the nominal gains in the box "
                "(Ki = 0 is an eigenvalue 1: no decay to prove)"
            )
        floored: dict[str, Any] = {}
        floors: dict[str, float] = {}
        notes: list[str] = []
        for ph, (lo, hi) in margin.items():
            lo = np.array(lo, dtype=float)
            floors[ph] = min(ki_floor * float(hi[1]), float(nom[1]))
            if floors[ph] < ki_floor * float(hi[1]):
                notes.append(f"{ph} Ki floor lowered to the nominal Ki {nom[1]:.4g} "
                             f"(below {ki_floor:g} x upper Ki {hi[1]:.4g})")  # fmt: skip
            lo[1] = max(lo[1], floors[ph])
            floored[ph] = (lo, np.array(hi, dtype=float))
        for note in notes:
            say(f"switching {g}: {note}")
        anchor: dict[str, Any] = {ph: nom for ph in floored}
        common: list[tuple[float, float | None]] = []
        scale, cert = largest_certified_box(fam, floored, anchor, ki_floor=1e-12, steps=steps,
                                            bisection_steps=bisection_steps, tried=common,
                                            plants=plants, phase_samples=phase_samples)  # fmt: skip
        tried = [({ph: s for ph in floored}, rho) for s, rho in common]
        if cert is None:
            raise ToolkitInputError(
                f"no switching certificate for {g} even at its nominal gains "
                f"{np.round(nom, 6).tolist()} with Ki floors {floors}"
            )
        scales = {ph: scale for ph in floored}
        if schedule is not None and scale < 1.0:
            lo_s, hi_s = scale, 1.0
            for _ in range(int(steps)):
                mid = 0.5 * (lo_s + hi_s)
                try:
                    cert_mid = certify_switching(
                        fam, _scaled(floored, nom, {"stance": mid, "swing": scale}),
                        bisection_steps=bisection_steps, plants=plants,
                        phase_samples=phase_samples,
                    )  # fmt: skip
                except NoCertificateError:
                    tried.append(({"stance": mid, "swing": scale}, None))
                    hi_s = mid
                    continue
                tried.append(({"stance": mid, "swing": scale}, cert_mid.rho))
                lo_s, cert, scales["stance"] = mid, cert_mid, mid
        say(f"switching {g}: certified at scales {scales}, decay {cert.rho:.9f}/sample; "
            "falsifying")  # fmt: skip
        worst = falsify_boxes(fam, cert.boxes, cert.config, seed=seed, sweeps=sweeps,
                              phase_samples=phase_samples)  # fmt: skip
        top = max(w.growth for w in worst.values())
        if not top <= cert.rho * (1 + 1e-9):
            raise ToolkitInputError(
                f"{g}: the falsifier found growth {top!r} per sample above the proven rate "
                f"{cert.rho!r}: nothing written"
            )
        record = {
            "worst_growth_per_sample": top,
            "searches": {k: {"growth": w.growth, "samples": w.samples, "where": w.kind}
                         for k, w in worst.items()},
            "seed": seed,
            "max_delta": 0.2,
            "sweeps": sweeps,
        }  # fmt: skip
        proofs[g] = certificate_to_dict(cert, record)
        proofs[g]["search"] = {
            "ki_floor_fraction": ki_floor,
            "ki_floor": floors,
            "notes": notes,
            "scale": scales,
            "volume_fraction": {ph: _volume_fraction(cert.boxes[ph], margin[ph])
                                for ph in cert.phases},
            "steps": steps,
            "bisection_steps": bisection_steps,
            "seconds": round(time.perf_counter() - start, 1),
            # Every box tried, in order: the size/decay trade-off the search saw.
            "tried": [
                {"scale": sc,
                 "volume_fraction": {ph: _volume_fraction(b, margin[ph])
                                     for ph, b in _scaled(floored, nom, sc).items()},
                 "decay_rate_per_sample": rho}
                for sc, rho in tried
            ],
        }  # fmt: skip
        if schedule is not None:
            for ph in PHASES:
                schedule[ph][g] = (np.array(cert.boxes[ph][0]), np.array(cert.boxes[ph][1]))
            lo = np.max([bounds[g][0], *(np.array(cert.boxes[ph][0]) for ph in PHASES)], axis=0)
            hi = np.min([bounds[g][1], *(np.array(cert.boxes[ph][1]) for ph in PHASES)], axis=0)
            bounds[g] = (lo, hi)
        else:
            bounds[g] = (np.array(cert.boxes["stance"][0]), np.array(cert.boxes["stance"][1]))
    return dataclasses.replace(gs, bounds=bounds, schedule=schedule, switching=proofs)


def verify_boxes(gs: GainSet, families: PlantFamilies, samples: int, source: str) -> None:
    """The margin spec on every box of ``gs`` over the plant family (the load-time re-check:
    corners, edge and face centres, ``samples`` random points and the nominal gains)."""
    from toolkit.robots import load_robot

    robot = load_robot(gs.robot)
    rng = np.random.default_rng(0)
    for g in gs.groups:
        if g not in families:
            raise ToolkitInputError(f"{source}: group {g!r} is not a joint group of {gs.robot}")
        limit = gs.spec.limit_for(float(robot.actuators[g].torque_limit))
        # The common box against every plant; a schedule's boxes against their phase's plants.
        boxes = [("box", gs.bounds[g], families[g])]
        if gs.schedule is not None:
            boxes += [(f"{p} box", gs.schedule[p][g], families[g].phase(p)) for p in PHASES]
        for what, (lo, hi), family in boxes:
            checker = FamilyChecker(family, gs.spec, limit)
            pts = np.vstack([box_points(lo, hi, samples, rng), gs.nominal[g][None]])
            chk, _, _ = checker.check(pts)
            bad = ~chk.passed.all(axis=-1)
            if bad.any():
                i = int(np.argmax(bad))
                failing = chk.failing((i, int(np.argmin(chk.passed[i]))))
                raise ToolkitInputError(
                    f"{source}: the {what} of group {g} does not verify: gains "
                    f"{np.round(pts[i], 6).tolist()} fail {', '.join(failing)}"
                )


@functools.lru_cache(maxsize=4)
def families_of(robot_name: str) -> PlantFamilies:
    """The robot's linearised plant families (cached: the loader asks for every file)."""
    from toolkit.plants import linearize
    from toolkit.robots import load_robot

    return linearize(load_robot(robot_name))


# ---------------------------------------------------------------------- helpers
def _check_plants(cert: SwitchingCertificate, families: PlantFamilies, where: str) -> None:
    if cert.group not in families:
        raise ToolkitInputError(f"{where}: {cert.group!r} is not a joint group of the robot")
    fam = families[cert.group]
    if cert.config.dt != fam.dt:
        raise ToolkitInputError(f"{where}: period {cert.config.dt} is not the plants' {fam.dt}")
    for ph in cert.phases:
        sub = fam.phase(ph)
        known = {sub.labels[i]: (float(sub.inertia[i]), float(sub.damping[i]),
                                 float(sub.stiffness[i])) for i in range(len(sub))}  # fmt: skip
        if not cert.plants[ph]:
            raise ToolkitInputError(f"{where}: no {ph} plant is listed")
        for label, *params in cert.plants[ph]:
            # To PLANT_RTOL: another build of Pinocchio moves the last bits of a parameter.
            if label not in known or not same_plant_parameters(params, known[label]):
                raise ToolkitInputError(f"{where}: {ph} plant {label} is not the robot's")
        # The env may meet any plant of the family, so a proof for some of them is not one.
        missing = sorted(set(known) - {row[0] for row in cert.plants[ph]})
        if missing:
            raise ToolkitInputError(
                f"{where}: {len(missing)} {ph} plants of the robot are not covered "
                f"(e.g. {missing[0]}); re-run sacpid certify"
            )


def _shared_matrices(lyapunov: Any) -> dict[str, Any]:
    """Per-plant Lyapunov matrices stored once each: most plants share one of the few the
    SDP solved for (:func:`~toolkit.certify.lmi.certify_switching`), so the file stays small.

    >>> d = _shared_matrices(np.stack([np.eye(2), 2 * np.eye(2), np.eye(2)]))
    >>> len(d["matrices"]), d["plant_matrix"]
    (2, [0, 1, 0])
    >>> bool(np.array_equal(_per_plant(d)[2], np.eye(2)))
    True
    """
    arr = np.asarray(lyapunov, dtype=float)
    flat = arr.reshape(arr.shape[0], -1)
    unique, first, index = np.unique(flat, axis=0, return_index=True, return_inverse=True)
    order = np.argsort(first)  # in the order the plants first use them
    rank = np.empty_like(order)
    rank[order] = np.arange(order.size)
    return {
        "matrices": unique[order].reshape(-1, *arr.shape[1:]).tolist(),
        "plant_matrix": rank[np.ravel(index)].tolist(),
    }


def _per_plant(stored: Any) -> np.ndarray:
    """``(M, n, n)`` per plant from :func:`_shared_matrices`' form (or a plain per-plant list)."""
    if isinstance(stored, Mapping):
        mats = np.asarray(stored["matrices"], dtype=float)
        index = np.asarray(stored["plant_matrix"])
        if mats.ndim != 3 or index.ndim != 1 or index.dtype.kind not in "iu":
            raise ValueError("lyapunov needs matrices (K, n, n) and integer plant_matrix (M,)")
        if index.size and (index.min() < 0 or index.max() >= mats.shape[0]):
            raise IndexError("plant_matrix names a matrix that is not stored")
        return mats[index]
    return np.asarray(stored, dtype=float)


def _box(b: Any) -> str:
    lo, hi = (np.asarray(x, dtype=float) for x in b)
    return "[" + ", ".join(f"{a:.6g}..{c:.6g}" for a, c in zip(lo, hi, strict=True)) + "]"


def _scaled(
    floored: Mapping[str, tuple[np.ndarray, np.ndarray]],
    anchor: np.ndarray,
    scales: Mapping[str, float],
) -> dict[str, Any]:
    """Each phase's box scaled about ``anchor`` by its scale (as ``largest_certified_box``)."""
    return {
        ph: (anchor + scales[ph] * (lo - anchor), anchor + scales[ph] * (hi - anchor))
        for ph, (lo, hi) in floored.items()
    }


def _volume_fraction(box: Any, outer: Any) -> float:
    """Volume of ``box`` over that of ``outer``, on the axes where ``outer`` has a width."""
    lo, hi = (np.asarray(b, dtype=float) for b in box)
    olo, ohi = (np.asarray(b, dtype=float) for b in outer)
    wide = ohi > olo
    return float(np.prod((hi - lo)[wide] / (ohi - olo)[wide]))
