"""The README results section's bullets that read one evaluation file each: Go1 (issue 18),
the battery objective (issue 16 item 3) and the evaluation suites (issue 17), each only when
its file exists. :mod:`docs_headline` assembles the section; the number formats live here.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, NamedTuple

__all__ = [
    "BATTERY_FILE",
    "GO1_FILE",
    "SUITE_FIXED",
    "SUITE_PATTERN",
    "battery_lines",
    "go1_lines",
    "suite_figures",
    "suite_lines",
]

GO1_FILE = "rl_eval_go1.json"  # Go1 end to end (issue 18): its SAC against its tuned schedule
#: The battery objective (issue 16 item 3): SAC against the schedule tuned on the same objective.
BATTERY_FILE = "rl_eval_paper_battery.json"
#: Suite results of ``sacpid evaluate --suite`` reported in the section (none: no bullet).
SUITE_PATTERN = "suite_*.json"
#: Controllers of a suite that are not policies.
SUITE_FIXED = ("hand", "nominal", "tuned", "oracle")


def suite_figures(doc: dict[str, Any], name: str) -> dict[str, Any]:
    """The headline figures of issue 17 for the policy ``name`` of a suite document.

    ``beats``: scenarios where its paired mean power change against the tuned schedule is
    below 0 with its tracking error within +5% of the tuned's (``beats_ci``: those whose paired
    95% interval lies below 0 too), of ``scenarios`` it ran in; ``gap_share``: the share of the
    tuned-to-oracle power gap it closes over the scenarios that have a gap (``gap_scenarios``;
    None without oracles); ``falls`` and ``episodes`` summed over the scenarios;
    ``certificate_violations`` summed (None where nothing was counted: no switching
    certificate); ``label``: the suite's own label of the row (``mean over training seeds
    (N)``, ``shipped policy's own numbers``, ...); ``power_range``: the smallest and largest
    paired mean power change against tuned over the scenarios, percent (None: none).
    """
    from toolkit.rl.suite import TRACKING_TOLERANCE  # the suite's tracking condition, +5%

    head = (doc.get("headline") or {}).get(name)
    beats = beats_ci = scenarios = falls = episodes = 0
    violations: list[int] = []
    changes: list[float] = []
    label = ""
    for s in doc["scenarios"]:
        rows = s["controllers"]
        if name not in rows:
            continue
        row, tuned = rows[name], rows["tuned"]
        label = label or row["label"]
        scenarios += 1
        falls += int(row["falls"])
        episodes += int(row["episodes"])
        if row.get("certificate_violations") is not None:
            violations.append(int(row["certificate_violations"]))
        if head is not None and s["name"] in head["per_scenario"]:
            tracking = bool(head["per_scenario"][s["name"]]["tracking_within_5pct"])
        else:
            limit = (1 + TRACKING_TOLERANCE) * tuned["tracking_rmse_rad"]["mean"]
            tracking = row["tracking_rmse_rad"]["mean"] <= limit
        power = row["vs_tuned"]["avg_mech_power_w"]
        if power["mean"] is not None:
            changes.append(float(power["mean"]))
        if tracking and power["mean"] is not None and power["mean"] < 0:
            beats += 1
            beats_ci += bool(power["ci_high"] is not None and power["ci_high"] < 0)
    gaps = [v for v in (head or {}).get("per_scenario", {}).values() if v["share"] is not None]
    return {
        "label": label,
        "scenarios": scenarios,
        "beats": beats,
        "beats_ci": beats_ci,
        "gap_share": head.get("overall_share") if head else None,
        "gap_scenarios": len(gaps),
        "falls": falls,
        "episodes": episodes,
        "certificate_violations": sum(violations) if violations else None,
        "power_range": (min(changes), max(changes)) if changes else None,
    }


def suite_lines(root: Path) -> list[str]:
    """One bullet per suite result file of ``root/data/results`` (:data:`SUITE_PATTERN`),
    one sub-bullet per policy (:func:`suite_figures`); ``[]`` when there is none.

    Raises ``ValueError`` for a matching file that is not a suite document.
    """
    from toolkit.rl.suite import SUITE_FORMAT

    out: list[str] = []
    for path in sorted((root / "data" / "results").glob(SUITE_PATTERN)):
        doc = json.loads(path.read_text())
        if doc.get("format") != SUITE_FORMAT:
            raise ValueError(f"{path.name} is not a suite result (format {SUITE_FORMAT})")
        prov = doc["provenance"]
        cfg = prov["config"]
        setting = "feedforward" if cfg["feedforward"] else "paper"
        oracle = ""
        if doc.get("headline"):
            room = suite_figures(doc, "oracle")["power_range"]
            oracle = " and each scenario's oracle (fixed gains tuned in it" + (
                f": {room[0]:+.1f}% to {room[1]:+.1f}% power against tuned, the room a "
                "per-scenario fixed schedule finds)" if room else ")"
            )  # fmt: skip
        specs = prov.get("policies") or []
        metadata = _policy_metadata(root, specs)  # read once, for the heading and the rows
        algos = _suite_algorithms(metadata)
        out += [
            "",
            f"- **Evaluation suite, {setting} setting{algos}** (`data/results/{path.name}`, "
            f"{_count(len(doc['scenarios']), 'scenario')}, {_count(cfg['episodes'], 'episode')} x "
            f"{cfg['seconds']:g} s "
            f"each on held-out seeds {_seeds(prov.get('eval_seeds'))}, the same for every "
            f"controller; against the tuned fixed schedule `{cfg['tuned']}`{oracle}). Targets "
            "of issue 17: less power than tuned at equal tracking in at least 80% of the "
            "scenarios, at least half of the tuned-to-oracle gap closed, 0 falls, 0 certificate "
            "violations.",
        ]
        names = dict.fromkeys(
            n for s in doc["scenarios"] for n in s["controllers"] if n not in SUITE_FIXED
        )
        trained = _suite_training(specs, metadata)
        for name in names:
            f = suite_figures(doc, name)
            n = f["scenarios"]
            share = f["gap_share"]
            gap = (
                f"closes {100 * share:.0f}% of the tuned-to-oracle power gap (summed over the "
                f"{_count(f['gap_scenarios'], 'scenario')} with a gap)"
                if share is not None
                else "no tuned-to-oracle gap to close (n/a)"
            )
            cv = f["certificate_violations"]
            lo_hi = f["power_range"]
            spread = (
                f"power against tuned {lo_hi[0]:+.1f}% to {lo_hi[1]:+.1f}% over the scenarios; "
                if lo_hi
                else ""
            )
            out.append(
                f"  - `{name}`, {f['label']}: {trained.get(name, '')}"
                "less power than tuned with tracking within +5% in "
                f"{f['beats']} of {_count(n, 'scenario')} ({100 * f['beats'] / n:.0f}%; "
                f"{f['beats_ci']} "
                f"with the paired 95% interval below 0); {gap}; {spread}"
                f"{_count(f['falls'], 'fall')} in "
                f"{_count(f['episodes'], 'episode')}; "
                + ("certificate violations not counted (no switching certificate)."
                   if cv is None else f"{cv} certificate violations.")
            )  # fmt: skip
    return out


def _policy_metadata(root: Path, specs: list[str]) -> list[tuple[str, str, dict[str, Any]]]:
    """``(name, path, metadata)`` of each ``NAME=PATH`` policy of a suite whose metadata (a
    bundle folder's ``NAME.json`` or a zip's sidecar) is readable, in the order given."""
    from toolkit.rl.result_plots import metadata_path

    out = []
    for spec in specs:
        name, _, path = spec.rpartition("=")
        try:
            doc = json.loads(metadata_path(root / path).read_text())
        except (OSError, ValueError):
            continue
        if isinstance(doc, dict):
            out.append((name, path, doc))
    return out


def _suite_algorithms(metadata: list[tuple[str, str, dict[str, Any]]]) -> str:
    """``", SAC"`` (``", TD3"``, ``", DDPG and SAC"``...): the algorithms of a suite's
    policies (:func:`_policy_metadata`), so that two suites of one setting with different
    learners are told apart; ``""`` when none names one."""
    names = sorted({str(doc["algo"]).upper() for _, _, doc in metadata if "algo" in doc})
    if not names:
        return ""
    return ", " + (names[0] if len(names) == 1 else f"{', '.join(names[:-1])} and {names[-1]}")


def _suite_training(
    specs: list[str], metadata: list[tuple[str, str, dict[str, Any]]]
) -> dict[str, str]:
    """``{name: "SAC, 200k agent steps; "}`` from each policy's metadata
    (:func:`_policy_metadata` of ``specs``), with the training seed and path for a name of one
    policy in ``specs``; nothing for a name whose metadata is not readable."""
    from collections import Counter

    out: dict[str, str] = {}
    count = Counter(spec.rpartition("=")[0] for spec in specs)
    for name, path, doc in metadata:
        try:
            algo, steps = str(doc["algo"]).upper(), int(doc["steps"])
        except (ValueError, KeyError, TypeError):
            continue
        seed = f", training seed {doc['seed']}, `{path}`" if count[name] == 1 else ""
        out.setdefault(name or "policy", f"{algo}, {_steps(steps)} agent steps{seed}; ")
    return out


def go1_lines(root: Path) -> list[str]:
    """The Go1 evaluation (issue 18), when its file exists: SAC against the tuned schedule,
    the mean over the training seeds (intervals over the seeds) and the policy picked by
    training return (the best mean return over its last 5 training episodes; its own numbers)."""
    run = _seeded_run(root, GO1_FILE, "tuned")
    if run is None:
        return []
    prov, sac, tuned, over, labels, picked, one, totals = run
    return [
        "",
        f"- **Go1** (`data/results/{GO1_FILE}`, paper setting, Go1's scheduled switching set, "
        f"SAC 50k steps x {len(labels)} training seeds; held-out seeds "
        f"{_seeds(prov.get('eval_seeds'))}, {prov.get('episodes_per_terrain')} per terrain on "
        f"flat, `rough:1`, `rough:2`): tuned fixed schedule "
        f"{_val(tuned, 'avg_mech_power_w', 2)} W mechanical, "
        f"{_val(tuned, 'tracking_rmse_rad', 4)} rad RMSE [95% interval over episodes]; "
        f"SAC, mean of the training seeds, against tuned: power "
        f"{_rel(sac, tuned, 'avg_mech_power_w', over.get('avg_mech_power_w'))}, "
        f"tracking error "
        f"{_rel(sac, tuned, 'tracking_rmse_rad', over.get('tracking_rmse_rad'))}, "
        f"CoT_mech {_rel(sac, tuned, 'cot_mech', over.get('cot_mech'))} "
        f"[95% interval over the seeds]; "
        f"the policy picked by training return (`{prov['policies'][picked]['path']}`), its own "
        f"result: {_val(one, 'avg_mech_power_w', 2)} W ({_rel(one, tuned, 'avg_mech_power_w')}), "
        f"{_val(one, 'tracking_rmse_rad', 4)} rad ({_rel(one, tuned, 'tracking_rmse_rad')}); "
        f"{totals['falls']} falls, {totals['gain_violations']} gain violations.",
    ]


def battery_lines(root: Path) -> list[str]:
    """The battery objective (issue 16 item 3), when its file exists: SAC charged for battery
    power against the fixed schedule tuned on the same objective (``tuned_battery``), battery
    energy per metre and tracking; the mean over the training seeds and the picked policy."""
    run = _seeded_run(root, BATTERY_FILE, "tuned_battery")
    if run is None:
        return []
    prov, sac, tuned, over, labels, picked, one, totals = run
    return [
        "",
        f"- **Battery objective** (`data/results/{BATTERY_FILE}`, paper setting, Solo12's "
        f"scheduled switching set, SAC charged for battery power, 48k steps x {len(labels)} "
        f"training seeds; held-out seeds {_seeds(prov.get('eval_seeds'))}, "
        f"{prov.get('episodes_per_terrain')} per terrain on flat, `rough:1`, `rough:2`): the "
        f"fixed schedule tuned on the same objective spends "
        f"{_val(tuned, 'battery_j_per_m', 1)} J/m of battery energy "
        f"({_val(tuned, 'avg_elec_power_w', 2)} W) at "
        f"{_val(tuned, 'tracking_rmse_rad', 4)} rad RMSE [95% interval over episodes]; SAC, "
        f"mean of the training seeds, against it: battery energy per metre "
        f"{_rel(sac, tuned, 'battery_j_per_m', over.get('battery_j_per_m'))}, battery "
        f"power {_rel(sac, tuned, 'avg_elec_power_w', over.get('avg_elec_power_w'))}, "
        f"tracking error "
        f"{_rel(sac, tuned, 'tracking_rmse_rad', over.get('tracking_rmse_rad'))} "
        f"[95% interval over the seeds] (target of issue 16: at least 5% less battery energy "
        f"per metre); the policy picked by training return "
        f"(`{prov['policies'][picked]['path']}`), its own result: "
        f"{_val(one, 'battery_j_per_m', 1)} J/m ({_rel(one, tuned, 'battery_j_per_m')}), "
        f"{_val(one, 'tracking_rmse_rad', 4)} rad ({_rel(one, tuned, 'tracking_rmse_rad')}); "
        f"{totals['falls']} falls, {totals['gain_violations']} gain violations.",
    ]


class _SeededRun(NamedTuple):
    prov: dict[str, Any]
    sac: dict[str, Any]
    tuned: dict[str, Any]
    over: dict[str, Any]
    labels: list[str]
    picked: str
    one: dict[str, Any]
    totals: dict[str, Any]


def _seeded_run(root: Path, name: str, baseline: str) -> _SeededRun | None:
    """The parts of a multi-seed ``sacpid evaluate`` file (``data/results/name``) that a
    bullet reports against ``baseline``: the provenance, the ``sac`` row (mean over the
    training seeds), the baseline's row, the changes over the seeds against it, the policy
    picked by training return (:func:`_picked`: its label and its own row) and the totals;
    None when the file does not exist."""
    path = root / "data" / "results" / name
    if not path.is_file():
        return None
    doc = json.loads(path.read_text())
    prov, ctrl, per_seed = doc["provenance"], doc["controllers"], doc.get("per_seed", {})
    labels = sorted(k for k in per_seed if k.startswith("sac/"))
    picked = _picked(root, prov, labels)
    over = doc.get("relative_change_over_seeds", {}).get("sac", {}).get(f"vs_{baseline}", {})
    return _SeededRun(
        prov, ctrl["sac"], ctrl[baseline], over, labels, picked, per_seed[picked],
        doc["totals"]["sac"],
    )  # fmt: skip


def _val(row: dict[str, Any], metric: str, digits: int) -> str:
    s = row[metric]
    if "ci_low" not in s:
        return f"{s['mean']:.{digits}f}"
    return f"{s['mean']:.{digits}f} [{s['ci_low']:.{digits}f}, {s['ci_high']:.{digits}f}]"


def _rel(
    row: dict[str, Any], base: dict[str, Any], metric: str, stat: dict[str, Any] | None = None
) -> str:
    return _pct(_change(row[metric]["mean"], base[metric]["mean"]), stat)


def _picked(root: Path, prov: dict[str, Any], labels: list[str]) -> str:
    """The label of the policy that the shipping rule picks (training data only, never the
    evaluation): :func:`toolkit.rl.sweep_ship.pick_trial` over each policy bundle's
    :func:`~toolkit.rl.sweep_ship.training_return`, the one rule of ``sacpid sweep --ship``.

    Raises ``ValueError`` when a policy's bundle has no training return (no curve, or a
    return that is not a number): the bullet would report a pick made among fewer seeds.
    """
    # Imported here: the rest of the section needs no toolkit import (docs_headline --help).
    from toolkit.rl.sweep_ship import pick_trial, training_return

    returns = {label: training_return(root / prov["policies"][label]["path"]) for label in labels}
    missing = [label for label, r in returns.items() if r["mean"] is None]
    picked = pick_trial(returns)
    if missing or picked is None:
        raise ValueError(f"no training return for {', '.join(missing or labels)} (its curve)")
    return str(picked["trial"])


def _change(value: float, base: float) -> float:
    return 100.0 * (value - base) / abs(base) if base else math.nan


def _pct(change: float, stat: dict[str, Any] | None) -> str:
    text = f"{change:+.1f}%"
    if stat is not None and stat.get("ci_low") is not None:
        text += f" [{stat['ci_low']:+.1f}, {stat['ci_high']:+.1f}]"
    return text


def _steps(n: int) -> str:
    return f"{n // 1000}k" if n >= 1000 and n % 1000 == 0 else f"{n:,}"


def _count(n: int, word: str) -> str:
    return f"{n} {word}" if n == 1 else f"{n} {word}s"


def _seeds(seeds: Any) -> str:
    return f"{seeds[0]}-{seeds[1]}" if isinstance(seeds, list) and len(seeds) == 2 else str(seeds)
