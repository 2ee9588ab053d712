"""The tables of ``sacpid certify``: rows, text and Markdown of a gain set's certificates.

Per group the margin summary (:func:`summary_rows`), per group and phase the margin schedule
(:func:`schedule_rows`) and the switched-system certificate (:func:`switching_rows`), and per
group the touchdown timing its proof covers (:func:`touchdown_rows`); each as plain text for
the command (:mod:`toolkit.commands.certify` prints them; ``sacpid demo`` too) and, for the
certificates, as Markdown for the docs. Every number is read from the gain set.

Examples
--------
>>> switching_table([]).splitlines()[0].split()[:4]
['group', 'phase', 'Kp', 'box']
"""

from __future__ import annotations

from typing import Any

__all__ = [
    "schedule_rows",
    "summary_rows",
    "switching_markdown",
    "switching_rows",
    "switching_table",
    "touchdown_markdown",
    "touchdown_rows",
    "touchdown_text",
]

#: The first columns of the per-phase tables (schedule, switching): group, phase, the box.
_PHASE_BOX_HEAD = f"{'group':<5} {'phase':<6} {'Kp box':<15} {'Ki box':<15} {'Kd box':<15}"


def switching_rows(gain_set) -> list[dict[str, Any]]:
    """One row per group and phase of a set's switching certificate (empty without one).

    Keys: group, phase, lower, upper, volume fraction of the margin box, scale, decay rate
    per sample, gait-cycle factor, falsified worst growth, vertex LMIs, plants, solver,
    solve seconds, switching model.
    """
    rows = []
    for g in gain_set.groups if gain_set.switching_certified else ():
        cert = gain_set.switching[g]
        search, model = cert.get("search", {}), cert["switching"]
        for ph in cert["phases"]:
            rows.append(
                {
                    "group": g,
                    "phase": ph,
                    "lower": cert["boxes"][ph]["lower"],
                    "upper": cert["boxes"][ph]["upper"],
                    "volume_fraction": search.get("volume_fraction", {}).get(ph),
                    "scale": search.get("scale", {}).get(ph),
                    "ki_floor": model["ki_floor"][ph],
                    "decay_rate_per_sample": cert["decay_rate_per_sample"],
                    "phase_rho_max": max(cert["phase_rho"][ph]),
                    "cycle_factor": cert["cycle_factor"],
                    "falsified_worst_growth": cert["falsification"]["worst_growth_per_sample"],
                    "vertex_lmis": 8 * len(cert["plants"][ph]),
                    "plants": [p["label"] for p in cert["plants"][ph]],
                    "solver": cert["solver"],
                    "solve_seconds": cert["solve_seconds"],
                    "gains": model["gains"],
                    "phase_samples": model["phase_samples"][ph],
                    "cycle_samples": sum(int(n) for n in model["phase_samples"].values()),
                    "decision_samples": model["decision_samples"],
                }
            )
    return rows


def switching_table(rows: list[dict[str, Any]]) -> str:
    """The certificate as text: per group and phase the box, its volume fraction of the
    margin box, the proven decay per sample, the falsified worst growth, LMIs and plants.

    >>> print(switching_table([]).splitlines()[0][:30])
    group phase  Kp box          K
    """
    head = (
        f"{_PHASE_BOX_HEAD} {'volume':>7} {'decay/sample':>12} {'worst found':>11} "
        f"{'LMIs':>4} {'solve s':>7}"
    )
    lines = [head, "-" * len(head)]
    for r in rows:
        vol = "-" if r["volume_fraction"] is None else f"{100 * r['volume_fraction']:.2g}%"
        lines.append(
            f"{_phase_box_cells(r)} {vol:>7} {r['decay_rate_per_sample']:>12.9f} "
            f"{r['falsified_worst_growth']:>11.9f} {r['vertex_lmis']:>4} {r['solve_seconds']:>7.1f}"
        )
    if rows:
        r = rows[0]
        lines.append(
            f"switching model: gains {r['gains']}; stance/swing phases of at least "
            f"{rows[0]['phase_samples']} samples (as certified), decisions every "
            f"{r['decision_samples']} samples (covered: any period); plants covered: "
            + ", ".join(f"{x['group']} {x['phase']} {len(x['plants'])}" for x in rows)
        )
    return "\n".join(lines)


def touchdown_rows(gain_set) -> list[dict[str, Any]]:
    """Per group of a switching-certified set, how early or late a touchdown its proof covers
    (:func:`toolkit.certify.touchdown.touchdown_coverage`, from the stored matrices; empty for a
    set without a certificate).

    >>> from toolkit.certify.gainset import load_gain_set
    >>> gs = load_gain_set("data/gainsets/solo12_scheduled_switching.json", verify=False)
    >>> [(r["group"], r["covered"]) for r in touchdown_rows(gs)][:1]
    [('HAA', False)]
    """
    from toolkit.certify.touchdown import touchdown_coverage

    if not gain_set.switching_certified:
        return []
    return [
        {"group": g, **touchdown_coverage(gain_set.switching[g], f"certificate of {g}")}
        for g in gain_set.groups
    ]


def touchdown_text(rows: list[dict[str, Any]]) -> str:
    """The touchdown-timing lines under the certificate table (see :func:`touchdown_rows`).

    >>> touchdown_text([])
    ''
    """
    if not rows:
        return ""
    lines = [
        "touchdown off the gait clock (the cycle bound falls as a phase lengthens, so the "
        "proof at the shortest durations covers every longer one):"
    ]
    for r in rows:
        n = r["certified_samples"]
        certified = "/".join(f"{ph} {k}" for ph, k in n.items())
        if not r["covered"]:
            lines.append(
                f"  {r['group']}: NOT covered off the clock ({r['reason']}); proven for "
                f"contact on the clock with phases of at least {certified} samples"
            )
            continue
        short, d = r["shortest_samples"], r["touchdown_shift_samples"]
        lines.append(
            f"  {r['group']}: certified at {certified} samples; still proven with stance >= "
            f"{short['stance']} (swing {n['swing']}), swing >= {short['swing']} (stance "
            f"{n['stance']}), or both shortened by {d}: touchdowns up to {d} samples early "
            f"or late (decay {r['decay_rate_at_shift']:.9f} per sample there)"
        )
    return "\n".join(lines)


def switching_markdown(path) -> str:
    """The trade-off table of a switching-certified gain-set file, as Markdown (for the docs).

    The file is loaded through :func:`~toolkit.certify.gainset.load_gain_set`, so only a
    proof that re-verifies is shown; every number is read from the file. A missing file or
    one without a certificate gives a one-line note instead.

    >>> switching_markdown("no/such.json").startswith("*No switching-certified")
    True
    """
    from pathlib import Path

    from toolkit.certify.gainset import load_gain_set

    p = Path(path)
    if not p.is_file():
        return f"*No switching-certified gain set at `{p.name}` yet.*\n"
    gs = load_gain_set(p, verify=False)
    rows = switching_rows(gs)
    if not rows:
        return f"*`{p.name}` carries no switching certificate.*\n"
    lines = [
        "| group | phase | Kp | Ki | Kd | volume of the margin box | proven decay per sample "
        "| per gait cycle | worst growth found | vertex LMIs |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in rows:
        box = _box_cells(r["lower"], r["upper"])
        cycle = r["decay_rate_per_sample"] ** r["cycle_samples"]
        vol = "-" if r["volume_fraction"] is None else f"{100 * r['volume_fraction']:.3g} %"
        lines.append(
            f"| {r['group']} | {r['phase']} | {box[0]} | {box[1]} | {box[2]} | {vol} "
            f"| {r['decay_rate_per_sample']:.9f} | {cycle:.4f} "
            f"| {r['falsified_worst_growth']:.9f} | {r['vertex_lmis']} |"
        )
    prov = gs.provenance
    lines += [
        "",
        f"Read from `data/gainsets/{p.name}` (re-verified on load), written by "
        f"`{prov.get('command', '-')}` (seed {prov.get('seed', '-')}, sac-pid-toolkit "
        f"{prov.get('toolkit_version', '-')}, commit "
        f"`{prov.get('switching', {}).get('commit') or '-'}`). Volume: of the phase's "
        "margin-certified box (Ki from 0); per gait cycle: the decay rate to the power of "
        "one stance plus one swing phase.",
    ]
    return "\n".join(lines) + "\n"


def touchdown_markdown(path) -> str:
    """How early or late a touchdown a switching-certified file's proof covers, as Markdown
    (for the docs; :func:`touchdown_rows`, every number from the file, re-verified on load).

    >>> touchdown_markdown("no/such.json").startswith("*No switching-certified")
    True
    """
    from pathlib import Path

    from toolkit.certify.gainset import load_gain_set

    p = Path(path)
    if not p.is_file():
        return f"*No switching-certified gain set at `{p.name}` yet.*\n"
    rows = touchdown_rows(load_gain_set(p, verify=False))
    if not rows:
        return f"*`{p.name}` carries no switching certificate.*\n"
    lines = [
        "| group | certified phases (samples) | shortest stance (swing as certified) "
        "| shortest swing (stance as certified) | touchdown early or late by up to "
        "| decay per sample there |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for r in rows:
        n = r["certified_samples"]
        certified = " / ".join(f"{ph} {k}" for ph, k in n.items())
        if not r["covered"]:
            worst = max(r.get("mismatch_growth_per_sample", {"-": float("nan")}).values())
            lines.append(f"| {r['group']} | {certified} | not covered | not covered "
                         "| not covered (gains on the clock, plants at contact) "
                         f"| one mismatched sample: growth up to {worst:.4g} |")  # fmt: skip
            continue
        short, d = r["shortest_samples"], r["touchdown_shift_samples"]
        lines.append(
            f"| {r['group']} | {certified} | {short['stance']} | {short['swing']} "
            f"| {d} samples (phases of at least {n['stance'] - d} / {n['swing'] - d}) "
            f"| {r['decay_rate_at_shift']:.9f} |"
        )
    lines += ["", f"Read from `data/gainsets/{p.name}` (`sacpid certify` prints the same)."]
    return "\n".join(lines) + "\n"


def schedule_rows(gain_set) -> list[dict[str, Any]]:
    """One row per group and phase of a scheduled set (empty when not scheduled)."""
    if not gain_set.scheduled:
        return []
    dwell = gain_set.evidence.get("schedule", {}).get("dwell", {})
    rows = []
    for g in gain_set.groups:
        cert = dwell.get(g, {})
        for phase, (lo, hi) in ((p, gain_set.schedule[p][g]) for p in gain_set.schedule):
            rows.append(
                {
                    "group": g,
                    "phase": phase,
                    "lower": lo.tolist(),
                    "upper": hi.tolist(),
                    "max_dwell_samples": cert.get("max_dwell_samples"),
                    "decision_updates_certified": cert.get("decision_updates_certified"),
                }
            )
    return rows


def summary_rows(gain_set) -> list[dict[str, Any]]:
    """One summary row per group: nominal gains, box, worst margins in the box, evidence."""
    rows = []
    for g in gain_set.groups:
        ev = gain_set.evidence.get(g, {})
        worst = ev.get("worst", {})
        lo, hi = gain_set.bounds[g]
        rows.append(
            {
                "group": g,
                "nominal": gain_set.nominal[g].tolist(),
                "lower": lo.tolist(),
                "upper": hi.tolist(),
                "worst_gain_margin_db": worst.get("gain_margin_db", {}).get("value"),
                "worst_phase_margin_deg": worst.get("phase_margin_deg", {}).get("value"),
                "worst_delay_margin_s": worst.get("delay_margin_s", {}).get("value"),
                "worst_ms": worst.get("ms", {}).get("value"),
                "adversarial_worst_ms": ev.get("adversarial", {}).get("worst_ms"),
                "samples": ev.get("samples"),
                "plants": ev.get("plants"),
            }
        )
    return rows


def _schedule_table(rows: list[dict[str, Any]]) -> str:
    head = f"{_PHASE_BOX_HEAD} {'dwell':>6} {'per-decision':>12}"
    lines = [head, "-" * len(head)]
    for r in rows:
        per_decision = {True: "yes", False: "no", None: "-"}[r["decision_updates_certified"]]
        lines.append(f"{_phase_box_cells(r)} {r['max_dwell_samples'] or '-':>6} {per_decision:>12}")
    lines.append(
        "dwell, per-decision: the margin schedule's dwell-time check (Ki = 0, gains fixed per "
        "phase); the switching certificate, where printed, supersedes it"
    )
    return "\n".join(lines)


def _table(rows: list[dict[str, Any]]) -> str:
    def f(x, fmt):
        return "-" if x is None else format(x, fmt)

    head = (
        f"{'group':<5} {'nominal Kp/Ki/Kd':<24} {'Kp box':<15} {'Ki box':<15} {'Kd box':<15} "
        f"{'GM dB':>6} {'PM deg':>6} {'Ms':>5} {'adv Ms':>6} {'samples':>8}"
    )
    lines = [head, "-" * len(head)]
    for r in rows:
        nom = "/".join(f"{v:.4g}" for v in r["nominal"])
        box = _box_cells(r["lower"], r["upper"])
        lines.append(
            f"{r['group']:<5} {nom:<24} {box[0]:<15} {box[1]:<15} {box[2]:<15} "
            f"{f(r['worst_gain_margin_db'], '6.2f')} {f(r['worst_phase_margin_deg'], '6.1f')} "
            f"{f(r['worst_ms'], '5.2f')} {f(r['adversarial_worst_ms'], '6.2f')} "
            f"{r['samples'] or 0:>4} x {r['plants'] or 0}"
        )
    return "\n".join(lines)


def _box_cells(lower, upper) -> list[str]:
    """``["lo-hi", ...]`` per gain, 4 significant digits: one box cell of every table here."""
    return [f"{lo:.4g}-{hi:.4g}" for lo, hi in zip(lower, upper, strict=True)]


def _phase_box_cells(row: dict[str, Any]) -> str:
    """A per-phase table's first cells for ``row``, under :data:`_PHASE_BOX_HEAD`."""
    box = _box_cells(row["lower"], row["upper"])
    return f"{row['group']:<5} {row['phase']:<6} {box[0]:<15} {box[1]:<15} {box[2]:<15}"
