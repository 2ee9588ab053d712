"""Spec check of many candidate gains against one plant family, and the box sample points.

:class:`FamilyChecker` is what both the design (:mod:`toolkit.certify.design`) and the
re-verification on load (:mod:`toolkit.certify.gainset`) call: margins of every candidate over
every plant through the vectorised engine, the peak step torque, and the spec verdict.
"""

from __future__ import annotations

import itertools

import numpy as np

from toolkit.certify.spec import MarginSpec, SpecCheck, spec_violations, step_peak_torque
from toolkit.loops import family_margins
from toolkit.margins import Margins
from toolkit.pid import PIDConfig
from toolkit.plants import PlantFamily, joint_plant_arrays

__all__ = ["FamilyChecker", "box_points"]


class FamilyChecker:
    """Spec check of many candidate gains against one plant family.

    Examples
    --------
    >>> from toolkit.plants import JointPlant
    >>> fam = PlantFamily("g", (JointPlant("g", "j", "op", 1e-3, 0.0, 2e-3, 0.0, 1e-3),), 1e-3)
    >>> chk = FamilyChecker(fam, MarginSpec(min_bandwidth_rad_s=0.0), 2.7)
    >>> chk.passes(np.array([[3.0, 0.0, 0.3], [3.0, 0.0, 0.0]])).tolist()
    [True, False]
    """

    def __init__(
        self,
        family: PlantFamily,
        spec: MarginSpec,
        torque_limit: float,
        config: PIDConfig | None = None,
    ) -> None:
        self.family, self.spec, self.torque_limit = family, spec, float(torque_limit)
        self.config = config or PIDConfig(dt=family.dt)
        self.plant_num, self.plant_den = joint_plant_arrays(family)
        self.evaluations = 0

    def margins(self, gains: np.ndarray) -> Margins:
        """Margins ``(N, M)`` of the candidates over the family."""
        g = np.atleast_2d(np.asarray(gains, dtype=float))
        self.evaluations += g.shape[0] * len(self.family)
        return family_margins(g, self.family, self.config)

    def check(self, gains: np.ndarray) -> tuple[SpecCheck, Margins, np.ndarray]:
        """``(SpecCheck, Margins, peak torque)``, each ``(N, M)``."""
        g = np.atleast_2d(np.asarray(gains, dtype=float))
        m = self.margins(g)
        peak = step_peak_torque(
            g,
            self.family,
            self.spec.step_size_rad,
            self.config,
            horizon_s=self.spec.horizon_s,
            plant_polynomials=(self.plant_num, self.plant_den),
        )
        return spec_violations(m, g, self.spec, self.torque_limit, peak_torque=peak), m, peak

    def passes(self, gains: np.ndarray) -> np.ndarray:
        """Whether each candidate meets the spec for every plant: ``(N,)`` bool."""
        return np.asarray(self.check(gains)[0].passed.all(axis=-1))


def box_points(
    lo: np.ndarray, hi: np.ndarray, n_random: int, rng: np.random.Generator, levels: int = 3
) -> np.ndarray:
    """Grid (``levels`` per axis: corners, edges, faces, centre) plus random interior points."""
    axes = [np.linspace(lo[i], hi[i], levels) for i in range(3)]
    grid = np.array(list(itertools.product(*axes)))
    rand = rng.uniform(lo, hi, (max(n_random, 0), 3))
    return np.vstack([grid, rand])
