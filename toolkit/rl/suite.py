"""The evaluation suite: every controller on a list of scenarios, paired on held-out seeds.

``sacpid evaluate --suite configs/eval_suite.toml`` reads a :class:`Suite` (:func:`load_suite`),
then for each scenario runs, through :func:`toolkit.rl.evaluate.evaluate` (the same episode
runner and statistics as ``sacpid evaluate``), the hand-tuned and nominal PIDs, the tuned fixed
schedule of the suite file, every ``--policy`` and the scenario's **oracle**: the fixed schedule
tuned in that very scenario (:mod:`toolkit.rl.suite_oracle`: the search of ``sacpid tune`` on
training seeds below 10000, so disjoint from the evaluation seeds, on the scenario's terrain
level, maximising the env's reward with the env's weights, seeded with the tuned schedule so
that its training-seed score is never below the tuned's), cached in ``--oracle-dir`` under
the key of what it was tuned for: a rerun reuses it, a change retunes it. Each scenario's
``oracle_check`` says whether the oracle still spends more power than the tuned schedule on
the held-out seeds at equal tracking (``worse_than_tuned``; the document's
``oracle_worse_than_tuned`` lists those scenarios).

A ``[defaults]`` table holds scenario fields every ``[[scenario]]`` starts from (the shipped
file: ``start_joint_noise_rad``, the seeded start-pose perturbation that makes the episodes on
flat ground without pushes differ from seed to seed, so that their intervals mean something).

Every controller runs the same seeds ``seed .. seed + episodes - 1`` (>= 10000) in a scenario,
so changes against the tuned schedule are **paired**: :func:`paired_change` takes the
per-episode differences and their 95% Student-t interval (:func:`toolkit.rl.evaluate.summarize`)
over the tuned schedule's mean. A policy name given several training seeds is averaged over
them episode by episode and labelled ``mean over training seeds``; one policy file is labelled
``shipped policy's own numbers`` when it lies in ``data/policies``. Each row keeps its
episodes' values (``per_episode``: the seeds and each metric, in seed order), so a rerun of
a few of them can be checked against the file.

**Headline** (:func:`gap_closed`): per scenario, the share of the tuned-to-oracle mechanical
power gap a policy closes, ``(P_tuned - P_policy) / (P_tuned - P_oracle)`` (1: as good as the
oracle; above 1: better; undefined where the oracle is no better than the tuned schedule), with
whether the policy's tracking error is within +5% of the tuned schedule's; overall, the summed
gaps closed over the summed gaps. The table and plot are :mod:`toolkit.rl.suite_report`'s.

Examples
--------
>>> d = paired_change([1.0, 2.0, 3.0], [2.0, 2.0, 2.0])
>>> d["mean"], d["n"]
(0.0, 3)
>>> round(gap_closed(10.0, 9.0, 8.0), 3)
0.5
"""

from __future__ import annotations

__all__ = [
    "SUITE_FORMAT",
    "TRACKING_TOLERANCE",
    "OracleBudget",
    "Suite",
    "gap_closed",
    "load_suite",
    "oracle_controller",
    "oracle_file",
    "paired_change",
    "run_suite",
]

import dataclasses
import math
import re
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from toolkit.envs.scenario import SCENARIO_KEYS, Scenario, scenario_from_mapping
from toolkit.errors import ToolkitInputError
from toolkit.rl.evaluate import check_eval_seed, summarize
from toolkit.rl.suite_oracle import (
    OracleBudget,
    oracle_check,
    oracle_controller,
    oracle_file,
    oracle_objective,
)

#: ``format`` of the suite's JSON.
SUITE_FORMAT = "sacpid-eval-suite/1"

#: Tracking condition of the headline: a policy's tracking error at most this over the tuned's.
TRACKING_TOLERANCE = 0.05

_SUITE_KEYS = ("episodes", "seconds", "seed", "feedforward", "tuned")
_NAME = re.compile(r"^[A-Za-z0-9_.-]{1,40}$")


@dataclass(frozen=True)
class Suite:
    """A list of named scenarios and how to run them.

    Attributes
    ----------
    scenarios : tuple of (str, Scenario)
    episodes : int
        Episodes per scenario and controller (the same seeds for every controller).
    seconds : float
        Episode length, s.
    seed : int
        First held-out seed (>= 10000).
    feedforward : bool
        The static feedforward setting (the policies' and the tuned schedule's).
    tuned : str
        The tuned fixed schedule (a ``sacpid tune`` file, ``data/baselines``).
    oracle : OracleBudget
    source : str
        The file read.
    """

    scenarios: tuple[tuple[str, Scenario], ...]
    episodes: int = 10
    seconds: float = 10.0
    seed: int = 20000
    feedforward: bool = False
    tuned: str = "data/baselines/tuned_paper_scheduled.json"
    oracle: OracleBudget = field(default_factory=OracleBudget)
    source: str = ""


def load_suite(path: str | Path) -> Suite:
    """Read a suite TOML: ``[suite]`` (episodes, seconds, seed, feedforward, tuned),
    ``[oracle]`` (:class:`OracleBudget`), ``[defaults]`` (optional: scenario fields every
    scenario starts from) and a ``[[scenario]]`` list (``name`` and any
    :class:`~toolkit.envs.scenario.Scenario` fields; the rest from ``[defaults]``, else
    nominal).

    Raises
    ------
    ToolkitInputError
        In one line naming the file and the bad table, key or value.

    Examples
    --------
    >>> s = load_suite(Path(__file__).parents[2] / "configs" / "eval_suite.toml")
    >>> len(s.scenarios) >= 11, s.episodes >= 10, s.seed >= 10000
    (True, True, True)
    """
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ToolkitInputError(f"suite file not found: {p}") from None
    except (OSError, tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ToolkitInputError(f"suite file {p} is not valid TOML: {exc}") from None
    unknown = [k for k in data if k not in ("suite", "oracle", "defaults", "scenario")]
    if unknown:
        raise ToolkitInputError(
            f"{p}: unknown key '{unknown[0]}' (tables: suite, oracle, defaults, scenario)"
        )
    top = data.get("suite", {})
    oracle = data.get("oracle", {})
    for table, value, keys in (("suite", top, _SUITE_KEYS), ("oracle", oracle, _ORACLE_KEYS)):
        if not isinstance(value, dict):
            raise ToolkitInputError(f"{p}: [{table}] must be a table")
        bad = [k for k in value if k not in keys]
        if bad:
            raise ToolkitInputError(f"{p}: unknown key '{table}.{bad[0]}'")
    defaults = data.get("defaults", {})
    if not isinstance(defaults, dict):
        raise ToolkitInputError(f"{p}: [defaults] must be a table")
    base = scenario_from_mapping(defaults, source=f"{p}: [defaults]")
    rows = data.get("scenario")
    if not isinstance(rows, list) or not rows or not all(isinstance(r, dict) for r in rows):
        raise ToolkitInputError(f"{p}: no scenario list (write [[scenario]] tables)")
    scenarios: list[tuple[str, Scenario]] = []
    for i, row in enumerate(rows):
        name = row.get("name")
        if not isinstance(name, str) or not _NAME.match(name):
            raise ToolkitInputError(
                f"{p}: scenario {i + 1} needs a name of letters, digits, '_', '-' or '.', "
                f"got {name!r}"
            )
        if any(n == name for n, _ in scenarios):
            raise ToolkitInputError(f"{p}: two scenarios are named {name!r}")
        values = {k: v for k, v in row.items() if k != "name"}
        s = scenario_from_mapping(values, base=base, source=f"{p}: scenario {name!r}")
        if s.terrain_level > 4:
            raise ToolkitInputError(
                f"{p}: scenario {name!r}: terrain_level must be in 0..4, got {s.terrain_level}"
            )
        scenarios.append((name, s))
    try:
        budget = OracleBudget(**oracle)
        suite = Suite(tuple(scenarios), **top, oracle=budget, source=str(p))
        _check_suite(suite)
    except ToolkitInputError as exc:
        raise ToolkitInputError(f"{p}: {exc}") from None
    except TypeError as exc:  # pragma: no cover - every key is checked above
        raise ToolkitInputError(f"{p}: {exc}") from None
    return suite


_ORACLE_KEYS = tuple(f.name for f in dataclasses.fields(OracleBudget))


def _check_suite(s: Suite) -> None:
    if isinstance(s.episodes, bool) or not isinstance(s.episodes, int) or s.episodes < 1:
        raise ToolkitInputError(f"suite.episodes must be an integer >= 1, got {s.episodes!r}")
    sec = s.seconds
    if isinstance(sec, bool) or not isinstance(sec, int | float) or not 0 < sec <= 3600:
        raise ToolkitInputError(f"suite.seconds must lie in (0, 3600], got {sec!r}")
    if isinstance(s.seed, bool) or not isinstance(s.seed, int):
        raise ToolkitInputError(f"suite.seed must be an integer, got {s.seed!r}")
    check_eval_seed(s.seed)
    if not isinstance(s.feedforward, bool):
        raise ToolkitInputError(f"suite.feedforward must be true or false, got {s.feedforward!r}")
    if not isinstance(s.tuned, str) or not s.tuned:
        raise ToolkitInputError(f"suite.tuned must be a tuned-gains file, got {s.tuned!r}")


def paired_change(values: Sequence[float], baseline: Sequence[float]) -> dict[str, Any]:
    """Percent change of paired episodes: the mean of ``values - baseline`` (episode by
    episode, the same seeds) and its 95% t-interval, over ``|mean(baseline)|``.

    Pairs with a non-finite member are dropped; ``n`` counts the rest. NaN when none is left
    or the baseline's mean is 0.

    Examples
    --------
    >>> r = paired_change([0.9, 1.8, 2.8], [1.0, 2.0, 3.0])
    >>> round(r["mean"], 3), r["ci_high"] < 0
    (-8.333, True)
    """
    a, b = np.asarray(values, float), np.asarray(baseline, float)
    if a.shape != b.shape:
        raise ToolkitInputError(f"paired values need equal lengths, got {a.size} and {b.size}")
    keep = np.isfinite(a) & np.isfinite(b)
    base = float(b[keep].mean()) if keep.any() else math.nan
    if not (math.isfinite(base) and abs(base) > 1e-12):
        return {"mean": math.nan, "ci_low": math.nan, "ci_high": math.nan, "n": int(keep.sum())}
    d = summarize(list(a[keep] - b[keep]))
    scale = 100.0 / abs(base)
    return {**{k: d[k] * scale for k in ("mean", "ci_low", "ci_high")}, "n": d["n"]}


def gap_closed(tuned: float, policy: float, oracle: float) -> float | None:
    """Share of the tuned-to-oracle gap that ``policy`` closes (``None`` without a gap).

    >>> gap_closed(10.0, 10.0, 10.0) is None
    True
    """
    gap = tuned - oracle
    ok = all(math.isfinite(x) for x in (tuned, policy, oracle))
    return (tuned - policy) / gap if ok and gap > 1e-12 else None


def _label(controllers: Sequence[Any], name: str) -> str:
    labels = [c for c in controllers if c.name == name]
    if len(labels) > 1:
        return f"mean over training seeds ({len(labels)})"
    c = labels[0]
    if c.is_policy:
        shipped = Path(c.policy_path).resolve().parent.name == "policies"
        return "shipped policy's own numbers" if shipped else "policy's own numbers"
    return {"tuned": "tuned fixed schedule", "oracle": "tuned in this scenario"}.get(
        name, "fixed gains"
    )


def _per_episode(episodes: Sequence[Any], controllers: Sequence[Any], name: str, key: str):
    """``{(level, seed): value}`` of a name, averaged over its training seeds."""
    labels = {c.label for c in controllers if c.name == name}
    acc: dict[tuple[int, int], list[float]] = {}
    for e in episodes:
        if e.label in labels:
            acc.setdefault((e.terrain_level, e.seed), []).append(e.metrics.get(key, math.nan))
    return {k: float(np.mean(v)) for k, v in sorted(acc.items())}


def _scenario_rows(
    summary: dict[str, Any], episodes: Sequence[Any], controllers: Sequence[Any]
) -> dict[str, Any]:
    rows: dict[str, Any] = {}
    names = list(dict.fromkeys(c.name for c in controllers))
    tuned = {k: _per_episode(episodes, controllers, "tuned", k) for k in _KEYS}
    for name in names:
        m = summary["controllers"][name]
        tot = summary["totals"][name]
        row: dict[str, Any] = {"label": _label(controllers, name), "episodes": tot["episodes"]}
        for key in _KEYS:
            row[key] = m.get(key)
        row["falls"] = tot["falls"]
        # Every held-out episode's value (a name's training seeds averaged), in seed order: for
        # one's own statistics, and to check a rerun of a few episodes against the file.
        per = {key: _per_episode(episodes, controllers, name, key) for key in _KEYS}
        row["per_episode"] = {
            "seeds": [seed for _, seed in per[_KEYS[0]]],
            **{key: list(per[key].values()) for key in _KEYS},
        }
        mine_eps = [e for e in episodes if e.label.split("/")[0] == name]
        viol = [e.certificate_violations for e in mine_eps if e.certificate_violations is not None]
        row["certificate_violations"] = int(sum(viol)) if viol else None
        if name != "tuned":
            row["vs_tuned"] = {}
            for key in _KEYS:
                mine = per[key]
                common = [k for k in mine if k in tuned[key]]
                row["vs_tuned"][key] = paired_change(
                    [mine[k] for k in common], [tuned[key][k] for k in common]
                )
        rows[name] = row
    return rows


#: Metrics of the suite's table (each with its paired change against the tuned schedule).
_KEYS = ("avg_mech_power_w", "tracking_rmse_rad")


def _headline(scenarios: list[dict[str, Any]], policies: Sequence[str]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for name in policies:
        per, gaps, closed = {}, 0.0, 0.0
        for s in scenarios:
            rows = s["controllers"]
            if "oracle" not in rows or name not in rows:
                continue
            p_t, p_o = rows["tuned"]["avg_mech_power_w"], rows["oracle"]["avg_mech_power_w"]
            p_p = rows[name]["avg_mech_power_w"]
            t_t, t_p = rows["tuned"]["tracking_rmse_rad"], rows[name]["tracking_rmse_rad"]
            share = gap_closed(p_t["mean"], p_p["mean"], p_o["mean"])
            track = t_p["mean"] <= (1 + TRACKING_TOLERANCE) * t_t["mean"]
            per[s["name"]] = {"share": share, "tracking_within_5pct": bool(track)}
            if "oracle_check" in s:  # no gap to close there: the oracle is the weaker one
                per[s["name"]]["oracle_worse_than_tuned"] = s["oracle_check"]["worse_than_tuned"]
            if share is not None:
                gaps += p_t["mean"] - p_o["mean"]
                closed += p_t["mean"] - p_p["mean"]
        out[name] = {
            "per_scenario": per,
            "overall_share": closed / gaps if gaps > 1e-12 else None,
            "tracking_within_5pct_in": sum(v["tracking_within_5pct"] for v in per.values()),
            "scenarios": len(per),
        }
    return out


def run_suite(
    suite: Suite,
    *,
    policies: Sequence[str] = (),
    oracle_dir: str | Path | None = None,
    oracle: bool = True,
    workers: int = 1,
    log: Any = None,
    episode_cache: str | Path | None = None,
) -> dict[str, Any]:
    """Run the suite (module docstring); returns its JSON document (without provenance).

    ``episode_cache`` (a folder) keeps the fixed-gain controllers' episodes (hand, nominal,
    tuned, the oracles) across runs: :func:`~toolkit.rl.evaluate.evaluate`'s.

    Raises
    ------
    ToolkitInputError
        As :func:`~toolkit.rl.evaluate.evaluate`, for a bad tuned file or policy, or when the
        oracle is asked without ``oracle_dir``.
    """
    from toolkit.rl.baselines import load_tuned_gains
    from toolkit.rl.controllers import load_policy, tuned_controller
    from toolkit.rl.evaluate import base_env_config, evaluate, fixed_controller

    say = log or (lambda _msg: None)
    ff = "static" if suite.feedforward else None
    fixed = [fixed_controller("hand"), fixed_controller("nominal")]
    tuned = tuned_controller("tuned", suite.tuned, feedforward=ff)
    pols = [load_policy(spec, feedforward=ff) for spec in policies]
    if oracle and oracle_dir is None:
        raise ToolkitInputError("the suite's oracle needs --oracle-dir DIR (or --no-oracle)")
    base = base_env_config([*pols, tuned], ff)
    tuned_cfg = tuned.meta["env_config"]
    # The oracle searches the tuned schedule's gain set and grouping in the evaluation's env.
    env = {**base.to_dict(), "gain_set": tuned_cfg.get("gain_set"),
           "grouping": tuned_cfg.get("grouping")}  # fmt: skip
    rows = []
    for name, scenario in suite.scenarios:
        controllers = [*fixed, tuned, *pols]
        if oracle:
            assert oracle_dir is not None
            controllers.append(oracle_controller(
                name, scenario, env, suite.oracle, oracle_dir, ff, say, tuned_file=suite.tuned
            ))  # fmt: skip
        say(f"scenario {name}: {len(controllers)} controllers x {suite.episodes} episodes")
        summary, episodes = evaluate(
            controllers, episodes=suite.episodes, seed=suite.seed,
            levels=[scenario.terrain_level], feedforward=ff, seconds=suite.seconds,
            workers=workers, scenario=scenario, episode_cache=episode_cache,
        )  # fmt: skip
        row: dict[str, Any] = {
            "name": name,
            "scenario": scenario.to_dict(),
            "controllers": _scenario_rows(summary, episodes, controllers),
        }
        if oracle:
            path = oracle_file(oracle_dir or ".", name)
            row["oracle_file"] = str(path)
            prov = load_tuned_gains(path).provenance
            row["oracle_check"] = oracle_check(row["controllers"], prov, TRACKING_TOLERANCE)
        rows.append(row)
    names = list(dict.fromkeys(c.name for c in pols))
    extra: dict[str, Any] = {}
    if oracle:
        extra["oracle_objective"] = oracle_objective(env)
        extra["oracle_worse_than_tuned"] = [
            r["name"] for r in rows if r["oracle_check"]["worse_than_tuned"]
        ]
    return {
        "format": SUITE_FORMAT,
        "scenarios": rows,
        **extra,
        "headline": _headline(rows, names) if oracle else {},
        "tracking_condition": f"policy tracking RMSE <= (1 + {TRACKING_TOLERANCE}) x tuned",
        "scenario_keys": list(SCENARIO_KEYS),
    }
