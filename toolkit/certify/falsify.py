"""Falsification beside the proof: adversarial switching sequences of the joint closed loops.

The certificate of :mod:`toolkit.certify.lmi` proves decay for every switching it covers; this
module searches for switching that grows, as an independent check and to show what an
uncertified box allows. The measure of a periodic sequence is its *growth per sample*,
``rho(A_K ... A_1)^(1 / samples)`` (spectral radius of the product over one period): above 1,
repeating the period diverges. Searches:

- :func:`vertex_search`: two box vertices alternated in blocks of ``m1`` and ``m2`` switching
  periods (every sample, or every 20-sample decision);
- :func:`random_search`: random vertex sequences of a fixed number of blocks;
- :func:`gait_search`: the env's timing. The joint alternates stance and swing phases (each
  with its plant and box); each phase's gains are a point ``lower + u (upper - lower)`` of
  its box, ``u`` changing at each decision by at most ``max_delta`` (a fraction of the box
  width, as the env's delta actions), periodic over ``cycles`` gait cycles. Every constant
  vertex schedule is tried, then coordinate ascent on the spectral radius of the product,
  moving one ``u`` coordinate of one decision at a time to the ends of its rate-feasible
  interval;
- :func:`falsify_boxes`: all of them on a group's phase boxes and extreme plants.

Examples
--------
>>> a = np.array([[0.5, 2.0], [0.0, 0.5]])
>>> round(sequence_growth([(a, 1), (a.T, 1)]), 3)   # two stable modes, unstable switching
2.118
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from toolkit.certify.lmi import box_vertices, trot_phase_samples
from toolkit.certify.switching import joint_closed_loops
from toolkit.errors import ToolkitInputError
from toolkit.pid import PIDConfig
from toolkit.plants import PlantFamily

__all__ = [
    "Growth",
    "falsify_boxes",
    "gait_search",
    "random_search",
    "sequence_growth",
    "vertex_search",
]


@dataclass(frozen=True)
class Growth:
    """The worst sequence a search found.

    Attributes
    ----------
    growth : float
        Growth per sample of the periodic sequence (``> 1``: it diverges).
    samples : int
        Samples in one period.
    kind : str
        Which search found it.
    sequence : tuple
        ``(label, samples)`` blocks: vertex indices, or per-decision gains and phase.
    """

    growth: float
    samples: int
    kind: str
    sequence: tuple[tuple[str, int], ...]

    @property
    def per_period(self) -> float:
        """Growth over one period, ``growth ** samples``."""
        return float(self.growth**self.samples)


def sequence_growth(blocks: Sequence[tuple[np.ndarray, int]]) -> float:
    """Growth per sample of the periodic sequence ``A_1^n_1, A_2^n_2, ...`` (first applied first).

    The product is renormalised after each block (its log scale kept), so long sequences
    neither overflow nor underflow.

    >>> round(sequence_growth([(np.diag([0.9, 0.5]), 3), (np.eye(2), 1)]), 6)
    0.924021
    """
    if not blocks:
        raise ToolkitInputError("sequence_growth needs at least one block")
    n = np.asarray(blocks[0][0]).shape[0]
    prod, log_scale, total = np.eye(n), 0.0, 0
    for a, count in blocks:
        if int(count) < 0:
            raise ToolkitInputError(f"block lengths must be >= 0, got {count}")
        power, log_power = _scaled_power(np.asarray(a, dtype=float), int(count))
        prod = power @ prod
        norm = np.abs(prod).max()
        if norm == 0.0:
            return 0.0
        prod /= norm
        log_scale += log_power + np.log(norm)
        total += int(count)
    if total == 0:
        raise ToolkitInputError("sequence_growth needs a positive number of samples")
    rho = np.abs(np.linalg.eigvals(prod)).max()
    if rho == 0.0:
        return 0.0
    return float(np.exp((np.log(rho) + log_scale) / total))


def _scaled_power(a: np.ndarray, count: int) -> tuple[np.ndarray, float]:
    """``a^count = exp(log_scale) * power`` by squaring, renormalised at every step."""
    power, log_scale = np.eye(a.shape[0]), 0.0
    base, log_base = a.copy(), 0.0
    while count:
        if count & 1:
            power = base @ power
            log_scale += log_base
            norm = np.abs(power).max()
            if norm == 0.0:
                return power, 0.0
            power /= norm
            log_scale += np.log(norm)
        count >>= 1
        if count:
            base = base @ base
            log_base *= 2
            norm = np.abs(base).max()
            if norm == 0.0:
                return np.zeros_like(a), 0.0
            base /= norm
            log_base += np.log(norm)
    return power, log_scale


def vertex_search(mats: np.ndarray, *, block_samples: int = 1, max_blocks: int = 12) -> Growth:
    """Worst alternation of two vertices, ``m1`` then ``m2`` blocks of ``block_samples``.

    Parameters
    ----------
    mats : array_like, shape (V, n, n)
        Vertex closed loops of one plant.
    block_samples : int
        Samples between switches (1: every sample; 20: every decision).
    max_blocks : int
        Largest ``m1``, ``m2``.

    Returns
    -------
    Growth

    Examples
    --------
    >>> a = np.array([[[0.5, 2.0], [0.0, 0.5]], [[0.5, 0.0], [2.0, 0.5]]])
    >>> g = vertex_search(a, max_blocks=3)
    >>> round(g.growth, 3), g.sequence
    (2.118, (('vertex 0', 1), ('vertex 1', 1)))
    """
    a = np.asarray(mats, dtype=float)
    v, n = a.shape[0], a.shape[-1]
    block = np.linalg.matrix_power(a, int(block_samples))
    powers = np.empty((v, max_blocks + 1, n, n))
    powers[:, 0] = np.eye(n)
    for m in range(1, max_blocks + 1):
        # Normalised per power, so that slow and fast vertices stay representable.
        powers[:, m] = block @ powers[:, m - 1]
    best = Growth(0.0, 1, "vertex", ())
    mult = np.arange(1, max_blocks + 1)
    for i, j in itertools.combinations_with_replacement(range(v), 2):
        prod = powers[j, 1:][None, :] @ powers[i, 1:][:, None]  # (m1, m2, n, n)
        rho = np.abs(np.linalg.eigvals(prod)).max(axis=-1)
        length = (mult[:, None] + mult[None, :]) * int(block_samples)
        with np.errstate(divide="ignore"):
            growth = np.exp(np.log(rho) / length)
        k1, k2 = np.unravel_index(int(np.argmax(growth)), growth.shape)
        if growth[k1, k2] > best.growth:
            blocks = ((f"vertex {i}", int(mult[k1]) * block_samples),
                      (f"vertex {j}", int(mult[k2]) * block_samples))  # fmt: skip
            best = Growth(float(growth[k1, k2]), int(length[k1, k2]), "vertex", blocks)
    return best


def random_search(
    mats: np.ndarray,
    *,
    block_samples: int = 20,
    blocks: int = 12,
    trials: int = 200,
    seed: int = 0,
) -> Growth:
    """Worst of ``trials`` random periodic vertex sequences of ``blocks`` blocks.

    >>> a = np.array([[[0.5, 2.0], [0.0, 0.5]], [[0.5, 0.0], [2.0, 0.5]]])
    >>> bool(random_search(a, block_samples=1, blocks=4, trials=20).growth > 1)
    True
    """
    a = np.asarray(mats, dtype=float)
    rng = np.random.default_rng(seed)
    block = np.linalg.matrix_power(a, int(block_samples))
    best = Growth(0.0, 1, "random", ())
    for _ in range(int(trials)):
        seq = rng.integers(a.shape[0], size=int(blocks))
        g = sequence_growth([(block[k], 1) for k in seq]) ** (1.0 / block_samples)
        if g > best.growth:
            labels = tuple((f"vertex {k}", int(block_samples)) for k in seq)
            best = Growth(g, int(blocks) * int(block_samples), "random", labels)
    return best


def gait_search(
    boxes: Mapping[str, tuple[Sequence[float], Sequence[float]]],
    plants: Mapping[str, tuple[float, float, float]],
    config: PIDConfig,
    *,
    phase_samples: Mapping[str, int] | None = None,
    decision_samples: int = 20,
    max_delta: float = 0.2,
    cycles: int = 2,
    sweeps: int = 2,
) -> Growth:
    """Worst gait-timed schedule within the per-decision bound (see the module docstring).

    Parameters
    ----------
    boxes : mapping
        ``"stance"`` and ``"swing"`` to ``(lower, upper)``.
    plants : mapping
        ``phase -> (inertia, damping, stiffness)``.
    config : PIDConfig
    phase_samples : mapping, optional
        Samples per phase (default: :func:`~toolkit.certify.lmi.trot_phase_samples`).
    decision_samples : int
    max_delta : float
        Largest change of ``u`` per decision, fraction of the box width, in ``(0, 1]``.
    cycles : int
        Gait cycles per period (2 at the trot: 900 samples = 45 decisions).
    sweeps : int
        Coordinate-ascent sweeps.

    Returns
    -------
    Growth
        ``sequence``: per block, ``"phase (Kp, Ki, Kd)"`` and its samples.

    Examples
    --------
    >>> box = ((3.0, 1.0, 0.3), (3.2, 1.2, 0.32))
    >>> g = gait_search({"stance": box, "swing": box}, {"stance": (0.012, 2e-3, -0.5),
    ...                  "swing": (0.002, 2e-3, 0.12)}, PIDConfig(dt=0.001), sweeps=0)
    >>> bool(g.growth < 1), g.samples
    (True, 900)
    """
    if set(boxes) != {"stance", "swing"} or set(plants) != {"stance", "swing"}:
        raise ToolkitInputError("gait_search needs 'stance' and 'swing' boxes and plants")
    if not (0.0 < max_delta <= 1.0):
        raise ToolkitInputError(f"max_delta must lie in (0, 1], got {max_delta}")
    ns = dict(phase_samples or trot_phase_samples(dt=config.dt))
    cycle = ns["stance"] + ns["swing"]
    period = cycle * int(cycles)
    if period % decision_samples:
        raise ToolkitInputError(f"{cycles} gait cycles are not a whole number of decisions")
    n_dec = period // decision_samples
    t = np.arange(period)
    phase_of = np.where(t % cycle < ns["stance"], 0, 1)  # 0 stance, 1 swing
    dec_of = t // decision_samples
    # Blocks of constant (decision, phase): where either changes.
    cut = np.flatnonzero(np.diff(dec_of * 2 + phase_of)) + 1
    starts = np.concatenate([[0], cut])
    lengths = np.diff(np.concatenate([starts, [period]]))
    blk_phase, blk_dec = phase_of[starts], dec_of[starts]
    lo = np.array([boxes[p][0] for p in ("stance", "swing")], dtype=float)
    width = np.array([boxes[p][1] for p in ("stance", "swing")], dtype=float) - lo
    plant = np.array([plants[p] for p in ("stance", "swing")], dtype=float)[blk_phase]

    def growth(u: np.ndarray) -> float:  # u: (2 phases, n_dec, 3)
        gains = lo[blk_phase] + u[blk_phase, blk_dec] * width[blk_phase]
        a = joint_closed_loops(plant[:, 0], plant[:, 1], plant[:, 2], gains, config)
        return sequence_growth(list(zip(a, lengths, strict=True)))

    corners = box_vertices((0, 0, 0), (1, 1, 1))
    best_val, best_u = -1.0, None
    for cs, cw in itertools.product(corners, corners):  # constant vertex schedules
        u = np.empty((2, n_dec, 3))
        u[0], u[1] = cs, cw
        val = growth(u)
        if val > best_val:
            best_val, best_u = val, u
    assert best_u is not None  # the loop above ran over 64 schedules
    u = best_u.copy()
    used = [np.unique(blk_dec[blk_phase == ph]) for ph in (0, 1)]
    for _ in range(int(sweeps)):
        improved = False
        for ph, k, c in itertools.product((0, 1), range(n_dec), range(3)):
            if k not in used[ph]:
                continue  # a decision spent wholly in the other phase (it only carries rate)
            prev, nxt = u[ph, k - 1, c], u[ph, (k + 1) % n_dec, c]
            low = max(0.0, prev - max_delta, nxt - max_delta)
            high = min(1.0, prev + max_delta, nxt + max_delta)
            keep = u[ph, k, c]
            for cand in (low, high):
                if low > high or cand == keep:
                    continue
                u[ph, k, c] = cand
                val = growth(u)
                if val > best_val + 1e-15:
                    best_val, keep, improved = val, cand, True
                u[ph, k, c] = keep
        if not improved:
            break
    gains = lo[blk_phase] + u[blk_phase, blk_dec] * width[blk_phase]
    names = ("stance", "swing")
    seq = tuple(
        (f"{names[p]} ({g[0]:.4g}, {g[1]:.4g}, {g[2]:.4g})", int(n))
        for p, g, n in zip(blk_phase, gains, lengths, strict=True)
    )
    return Growth(float(best_val), int(period), "gait", seq)


def falsify_boxes(
    family: PlantFamily,
    boxes: Mapping[str, tuple[Sequence[float], Sequence[float]]],
    config: PIDConfig | None = None,
    *,
    decision_samples: int = 20,
    max_delta: float = 0.2,
    sweeps: int = 1,
    seed: int = 0,
    phase_samples: Mapping[str, int] | None = None,
) -> dict[str, Growth]:
    """Every search on a group's phase boxes at its extreme plants; the worst of each kind.

    Extreme plants: per phase, those of least and greatest inertia and stiffness. Keys:
    ``"sample"`` (vertex switching every sample), ``"decision"`` (every decision),
    ``"random"``, and with two phases ``"gait"`` (every stance/swing extreme-plant pair, with
    ``phase_samples`` passed to :func:`gait_search`: the phases the proof assumes).

    Examples
    --------
    >>> from toolkit.plants import JointPlant
    >>> fam = PlantFamily("KFE", (JointPlant("KFE", "j", "swing", 0.002, 0.12, 2e-3, 0.0,
    ...                                      0.001),), dt=0.001)
    >>> worst = falsify_boxes(fam, {"swing": ((3.0, 1.0, 0.3), (3.2, 1.2, 0.32))})
    >>> sorted(worst), bool(max(g.growth for g in worst.values()) < 1)
    (['decision', 'random', 'sample'], True)
    """
    cfg = config or PIDConfig(dt=family.dt)
    extreme: dict[str, list[tuple[float, float, float]]] = {}
    out: dict[str, Growth] = {}

    def keep(key: str, g: Growth, where: str) -> None:
        if key not in out or g.growth > out[key].growth:
            out[key] = Growth(g.growth, g.samples, f"{g.kind} at {where}", g.sequence)

    for ph, (lo, hi) in boxes.items():
        sub = family.phase(ph)
        idx = sorted({int(f(a)) for f in (np.argmin, np.argmax)
                      for a in (sub.inertia, sub.stiffness)})  # fmt: skip
        extreme[ph] = [(sub.inertia[i], sub.damping[i], sub.stiffness[i]) for i in idx]
        for i, (j, b, k) in zip(idx, extreme[ph], strict=True):
            mats = joint_closed_loops(j, b, k, box_vertices(lo, hi), cfg)
            where = f"{ph} {sub.labels[i]}"
            keep("sample", vertex_search(mats, block_samples=1), where)
            keep("decision", vertex_search(mats, block_samples=decision_samples), where)
            keep("random", random_search(mats, block_samples=decision_samples, seed=seed), where)
    if set(boxes) == {"stance", "swing"}:
        for ps, pw in itertools.product(extreme["stance"], extreme["swing"]):
            g = gait_search(boxes, {"stance": ps, "swing": pw}, cfg,
                            phase_samples=phase_samples, decision_samples=decision_samples,
                            max_delta=max_delta, sweeps=sweeps)  # fmt: skip
            keep("gait", g, f"J {ps[0]:.4g}/{pw[0]:.4g}")
    return out
