"""The evaluation suite's per-scenario oracle: a fixed schedule tuned in that very scenario.

:func:`oracle_controller` tunes it with :func:`toolkit.rl.baselines.tune_fixed_gains` (the
search of ``sacpid tune``) in the scenario, on training seeds (below 10000, disjoint from the
evaluation's), on the scenario's terrain level, in the tuned schedule's gain set and grouping.
The search **maximises the mean episode return of the env's reward with the env's weights**
(:func:`oracle_objective`), not power alone, and it is seeded with the suite's tuned fixed
schedule as a candidate (right after the nominal, :data:`ORACLE_SEEDING`), so the oracle's
training-seed score is never below the tuned schedule's: it is at least as good as tuned on
its own terms. Its provenance records both scores (``seeded_with``).

Each oracle is cached in ``--oracle-dir`` as a ``sacpid tune`` file (:func:`oracle_file`)
whose provenance holds the key of what it was tuned for (scenario, env, budget, the seeding
rule and the tuned gains it was seeded with): a rerun reuses it, any change retunes it.

On the held-out seeds the oracle may still spend more power than the tuned schedule (a
different objective, a small budget, other seeds): :func:`oracle_check` says so per scenario,
and the suite's headline then has no gap to close there.

Examples
--------
>>> OracleBudget().candidates, oracle_file("runs/oracles", "rough1").name
(24, 'oracle_rough1.json')
>>> oracle_objective({"w_power": 0.1, "robot": "solo12"})["weights"]
{'w_power': 0.1}
"""

from __future__ import annotations

__all__ = [
    "ORACLE_SEEDING",
    "OracleBudget",
    "oracle_check",
    "oracle_controller",
    "oracle_file",
    "oracle_key",
    "oracle_objective",
]

import hashlib
import json
import math
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from toolkit.envs.scenario import Scenario
from toolkit.errors import ToolkitInputError

#: How the oracle's search is seeded (part of its cache key: a change retunes every oracle).
ORACLE_SEEDING = "tuned-schedule-as-candidate/1"


@dataclass(frozen=True)
class OracleBudget:
    """The search budget of each scenario's oracle (:func:`~toolkit.rl.baselines.
    tune_fixed_gains`): candidates, refinements, episodes per candidate, their length and
    the search seed. The tuned fixed schedule runs on top of ``candidates``."""

    candidates: int = 24
    refine: int = 8
    seeds: int = 3
    seconds: float = 5.0
    seed: int = 0

    def __post_init__(self) -> None:
        for name, low in (("candidates", 1), ("refine", 0), ("seeds", 1), ("seed", 0)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or not low <= v <= 100_000:
                raise ToolkitInputError(f"oracle.{name} must be an integer >= {low}, got {v!r}")
        v = self.seconds
        if isinstance(v, bool) or not isinstance(v, int | float) or not 0 < v <= 60:
            raise ToolkitInputError(f"oracle.seconds must lie in (0, 60], got {v!r}")


def oracle_file(oracle_dir: str | Path, name: str) -> Path:
    """The cache file of scenario ``name``'s oracle.

    >>> oracle_file("d", "nominal").as_posix()
    'd/oracle_nominal.json'
    """
    return Path(oracle_dir) / f"oracle_{name}.json"


def oracle_key(scenario: Scenario, env: dict[str, Any], budget: OracleBudget, tuned: Any) -> str:
    """The cache key of an oracle (16 hex digits): a hash of what it is tuned for, the
    scenario, the flat env config it is tuned in, the budget, the seeding rule
    (:data:`ORACLE_SEEDING`) and the tuned gains it is seeded with.

    >>> a = oracle_key(Scenario(), {}, OracleBudget(), [[1.0, 0.0, 0.1]])
    >>> len(a), a == oracle_key(Scenario(), {}, OracleBudget(), [[1.0, 0.0, 0.2]])
    (16, False)
    """
    import numpy as np

    doc = {
        "scenario": scenario.to_dict(), "env": env, "budget": vars(budget),
        "seeding": {"rule": ORACLE_SEEDING, "tuned_gains": np.asarray(tuned, float).tolist()},
    }  # fmt: skip
    return hashlib.sha256(json.dumps(doc, sort_keys=True, default=str).encode()).hexdigest()[:16]


def oracle_objective(env: dict[str, Any]) -> dict[str, Any]:
    """What the oracle maximises, for the suite's document and table: the env's reward with
    the weights of ``env`` (a flat env config), its terms and the seeding.

    >>> oracle_objective({"w_power": 0.1, "power_source": "battery"})["power_source"]
    'battery'
    """
    from toolkit.envs.config_sections import RewardConfig

    names = [f.name for f in fields(RewardConfig)]
    return {
        "maximises": "mean episode return of the env's reward on training seeds (< 10000)",
        "reward": "R = -w_power P - w_energy E + w_stability S - w_delta_kp |dKp| "
        "- w_delta_kd |dKd| - w_tracking e_rms (- fall_penalty on a fall)",
        "weights": {k: env[k] for k in names if k.startswith("w_") and k in env},
        **{k: env[k] for k in ("energy_term", "power_source", "fall_penalty") if k in env},
        "seeding": ORACLE_SEEDING + ": the tuned fixed schedule is candidate 1 of the search",
    }


def oracle_controller(
    name: str,
    scenario: Scenario,
    env: dict[str, Any],
    budget: OracleBudget,
    oracle_dir: str | Path,
    feedforward: str | None,
    log: Any,
    *,
    tuned_file: str | Path,
) -> Any:
    """The scenario's oracle: reuse its cache file when its key matches, else tune (and write)
    it; ``log(message)`` says which. The controller's env config is the task's (the scenario
    is applied at run time), so it compares with the others.

    Parameters
    ----------
    name : str
        The scenario's name (its cache file :func:`oracle_file`).
    scenario : Scenario
    env : dict
        The flat env config it is tuned in (the scenario's fields replaced).
    budget : OracleBudget
    oracle_dir : path
    feedforward : {None, "static"}
    log : callable
    tuned_file : path
        The suite's tuned fixed schedule: a candidate of the search (module docstring).

    Raises
    ------
    ToolkitInputError
        When the tuned schedule's gains do not fit the oracle's action groups.
    """
    from toolkit.rl.baselines import load_tuned_gains, save_tuned_gains, tune_fixed_gains
    from toolkit.rl.config import AgentConfig, CurriculumConfig, EnvSection
    from toolkit.rl.controllers import Controller, tuned_controller

    tune_env = {**env, **scenario.env_overrides()}
    tune_env.pop("initial_gains", None)
    start = load_tuned_gains(tuned_file)
    seeding = {"rule": ORACLE_SEEDING, "tuned_gains": start.gains.tolist()}
    key = oracle_key(scenario, tune_env, budget, start.gains)
    path = oracle_file(oracle_dir, name)
    cached = path.is_file() and load_tuned_gains(path).provenance.get("oracle_key") == key
    if cached:
        log(f"oracle {name}: reusing {path}")
    else:
        log(f"oracle {name}: tuning ({budget.candidates + budget.refine + 1} candidates)")
        config = AgentConfig(
            env=EnvSection(overrides=tune_env), curriculum=CurriculumConfig(enabled=False)
        )
        source = f"tuned fixed schedule {tuned_file}"
        try:
            tuned = tune_fixed_gains(
                config, candidates=budget.candidates, refine=budget.refine, seeds=budget.seeds,
                seconds=budget.seconds, seed=budget.seed, levels=[scenario.terrain_level],
                command=f"sacpid evaluate --suite ... (oracle of scenario {name!r})",
                extra_candidates={source: start.gains},
            )  # fmt: skip
        except ToolkitInputError as exc:
            raise ToolkitInputError(f"oracle {name}: {exc}") from None
        extra = tuned.provenance["extra_candidates"][0]
        tuned.provenance.update(
            oracle_key=key, scenario=scenario.to_dict(), suite=name,
            objective=oracle_objective(tune_env),
            seeded_with={
                **seeding, "tuned_file": str(tuned_file), "candidate_index": extra["index"],
                "clipped_into_box": extra["clipped"],
                "tuned_training_score": extra["score"], "oracle_training_score": tuned.score,
            },
        )  # fmt: skip
        path.parent.mkdir(parents=True, exist_ok=True)
        save_tuned_gains(tuned, path)
    c = tuned_controller("oracle", path, feedforward=feedforward)
    meta = dict(c.meta)
    nominal = Scenario().env_overrides()  # `env` leaves out an added field at its default
    meta["env_config"] = {**meta["env_config"], **{k: env.get(k, nominal[k]) for k in _TASK_KEYS}}
    return Controller(c.name, c.label, c.initial_gains, None, meta)


#: The env fields a scenario sets: the oracle's are put back to the task's for the checks.
_TASK_KEYS = tuple(Scenario().env_overrides())


def oracle_check(
    rows: dict[str, Any], provenance: dict[str, Any], tolerance: float
) -> dict[str, Any]:
    """How one scenario's oracle compares with the tuned schedule.

    On the training seeds: both scores from the oracle's provenance (the oracle's is never
    below, by its seeding). On the held-out seeds: the paired power and tracking changes and
    a ``status``: ``better`` (less power), ``worse`` (more power at tracking no better than
    ``(1 - tolerance)`` times the tuned's: **worse than tuned for power at equal tracking**),
    ``trades power for tracking`` (more power, tracking better by more than the tolerance) or
    ``n/a`` (no finite power).

    >>> row = lambda p, t: {"avg_mech_power_w": {"mean": p}, "tracking_rmse_rad": {"mean": t}}
    >>> oracle_check({"tuned": row(5.0, 0.05), "oracle": row(5.2, 0.05)}, {}, 0.05)["status"]
    'worse'
    """
    seeded = provenance.get("seeded_with") or {}
    o, t = rows["oracle"], rows["tuned"]
    p_o, p_t = o["avg_mech_power_w"]["mean"], t["avg_mech_power_w"]["mean"]
    e_o, e_t = o["tracking_rmse_rad"]["mean"], t["tracking_rmse_rad"]["mean"]
    if not all(isinstance(x, int | float) and math.isfinite(x) for x in (p_o, p_t, e_o, e_t)):
        status = "n/a"
    elif p_o <= p_t:
        status = "better"
    elif e_o >= (1 - tolerance) * e_t:
        status = "worse"
    else:
        status = "trades power for tracking"
    change = o.get("vs_tuned") or {}
    return {
        "training_score": seeded.get("oracle_training_score"),
        "tuned_training_score": seeded.get("tuned_training_score"),
        "seeded_with_tuned": bool(seeded),
        "power_vs_tuned": change.get("avg_mech_power_w"),
        "tracking_vs_tuned": change.get("tracking_rmse_rad"),
        "status": status,
        "worse_than_tuned": status == "worse",
    }
