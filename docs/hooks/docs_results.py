"""The reproduction tables: the paper's claims beside what ``data/results/`` holds.

Results files are written late by ``sacpid evaluate`` (issue 5) and by the sim-versus-model
validation (issue 4). This module renders whatever exists and says plainly what does not:

* a *controller table* is a mapping ``controller -> {metric: {mean, ci_low, ci_high}}``
  anywhere in a JSON file (at the top level, or under a key such as ``controllers``, a terrain
  or a setting); each becomes a table of means with their 95% confidence intervals, and the
  relative change of every other controller against the ``hand`` and ``nominal`` baselines;
* the claims table reads the policy rows (``sac`` first) against ``hand`` for the metrics the
  paper names, and shows "not measured yet" where no file has them;
* a top-level list of records (``summary``, ``runs``, ...) becomes a table, a statistic
  ``{mean, ci_low, ci_high}`` shown as ``mean [ci_low, ci_high]`` and ``{mean, min, max}`` as
  ``mean (min..max)``; lists other than ``summary`` are folded;
* an evaluation-suite file (``sacpid evaluate --suite``, format ``sacpid-eval-suite/1``) gets
  its own table (:func:`suite_markdown`): per scenario the tuned schedule's power and tracking
  and every other controller's paired change against it, then one line per policy with the
  headline figures of the README's suite bullet;
* every file is listed with its protocol keys and provenance.

Nothing here invents a number: every value shown is read from a file, with that file named.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

#: The paper's claims against a fixed-gain PID (Section IV), with the metric keys that measure
#: them in ``sacpid evaluate`` JSON. Lower is better for each.
CLAIMS: tuple[tuple[str, str, str], ...] = (
    ("Average power", "avg_mech_power_w", "-20 to -25 %"),
    ("Trajectory tracking error", "tracking_rmse_rad", "-12 %"),
    ("Cost of transport (ours electrical, the paper's mechanical)", "cot", "-18 %"),
)
#: The sample-efficiency claim has no single metric: it needs SAC and DDPG learning curves.
SAMPLE_EFFICIENCY = "better sample efficiency and convergence than DDPG"
NOT_MEASURED = "not measured yet"
#: Fixed-gain baselines: relative-change tables are made against each one present; `tuned`
#: is the `sacpid tune` fixed schedule of the evaluation files that have one.
BASELINES = ("hand", "nominal", "tuned")
#: Metric keys in table order (the ``sacpid simulate`` keys plus the evaluation counters).
METRIC_ORDER = (
    "avg_mech_power_w",
    "avg_elec_power_w",
    "id_floor_power_w",
    "cot",
    "tracking_rmse_rad",
    "roll_pitch_var",
    "distance_m",
    "fell",
    "falls",
    "fallbacks",
    "gain_violations",
)
#: Keys read as the protocol when a results file (or its ``provenance``) has them.
PROTOCOL_KEYS = (
    "command",
    "setting",
    "feedforward",
    "terrain_levels",
    "terrain",
    "episodes",
    "episodes_per_terrain",
    "episode_seconds",
    "eval_seeds",
    "seed",
    "seeds",
    "seed_split",
    "training_seeds",
    "policies",
    "version",
    "commit",
    "date",
)
#: Tables the claims are read from, when a file has them (else every table with ``hand``).
MAIN_TABLES = ("controllers", "(top level)")


@dataclass(frozen=True)
class ControllerTable:
    """One ``controller -> metric -> {mean, ci_low, ci_high}`` mapping found in a file."""

    file: str
    where: str
    rows: Mapping[str, Mapping[str, Mapping[str, float]]]


@dataclass(frozen=True)
class ResultFile:
    """A JSON file of ``data/results/`` with its tables, protocol and provenance."""

    path: str
    tables: tuple[ControllerTable, ...]
    protocol: Mapping[str, Any]
    provenance: Any
    keys: tuple[str, ...]
    error: str | None = None
    records: Mapping[str, list[Mapping[str, Any]]] = field(default_factory=dict)
    passed: bool | None = None
    suite: Mapping[str, Any] | None = None


def _is_stat(v: Any) -> bool:
    return isinstance(v, Mapping) and "mean" in v


def _is_controller_table(d: Any) -> bool:
    if not isinstance(d, Mapping) or not d:
        return False
    rows = [v for v in d.values() if isinstance(v, Mapping)]
    return bool(rows) and all(any(_is_stat(x) for x in r.values()) for r in rows)


def _find_tables(d: Any, where: str, depth: int = 0) -> Iterator[tuple[str, Mapping]]:
    if not isinstance(d, Mapping) or depth > 4:
        return
    if _is_controller_table(d):
        yield where or "(top level)", d
        return
    for k, v in d.items():
        if k in ("provenance", "config"):
            continue
        yield from _find_tables(v, f"{where}/{k}" if where else str(k), depth + 1)


def load_results(results_dir: Path, root: Path | None = None) -> list[ResultFile]:
    """Every ``*.json`` under ``results_dir`` (recursively, sorted), parsed and classified."""
    from toolkit.rl.suite import SUITE_FORMAT  # the format of `sacpid evaluate --suite` files

    out: list[ResultFile] = []
    if not results_dir.is_dir():
        return out
    for p in sorted(results_dir.rglob("*.json")):
        rel = str(p.relative_to(root)) if root else p.name
        try:
            data = json.loads(p.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            out.append(ResultFile(rel, (), {}, None, (), error=f"unreadable: {exc}"))
            continue
        if not isinstance(data, Mapping):
            out.append(ResultFile(rel, (), {}, None, (), error="not a JSON object"))
            continue
        tables = tuple(
            ControllerTable(rel, where, {k: v for k, v in t.items() if isinstance(v, Mapping)})
            for where, t in _find_tables(data, "")
        )
        prov = data.get("provenance")
        prov = prov if isinstance(prov, Mapping) else {}
        protocol = {k: data.get(k, prov.get(k)) for k in PROTOCOL_KEYS if k in data or k in prov}
        records = {
            k: v
            for k, v in data.items()
            if isinstance(v, list) and v and all(isinstance(r, Mapping) for r in v)
        }
        passed = data.get("passed") if isinstance(data.get("passed"), bool) else None
        if data.get("format") == SUITE_FORMAT:  # drawn by suite_markdown, not generically
            tables, records = (), {}
        out.append(
            ResultFile(
                rel,
                tables,
                protocol,
                data.get("provenance"),
                tuple(data),
                records=records,
                passed=passed,
                suite=data if data.get("format") == SUITE_FORMAT else None,
            )
        )
    return out


def suite_markdown(doc: Mapping[str, Any]) -> str:
    """An evaluation-suite document as Markdown: one row per scenario with the tuned fixed
    schedule's mechanical power and tracking RMSE, then for every other controller its paired
    mean change against tuned with the 95% interval (power above, tracking below); then one
    line per policy with ``headline_bullets.suite_figures``' headline (the README's numbers).
    """
    import headline_bullets

    scenarios = doc["scenarios"]
    names = [n for n in scenarios[0]["controllers"] if n != "tuned"]

    def change(row: Mapping[str, Any] | None, key: str) -> str:
        ch = ((row or {}).get("vs_tuned") or {}).get(key) or {}
        if ch.get("mean") is None or not math.isfinite(ch["mean"]):
            return "-"
        return f"{ch['mean']:+.1f}% [{ch['ci_low']:+.1f}, {ch['ci_high']:+.1f}]"

    lines = [
        "| scenario | `tuned`: power (W), tracking (rad) | "
        + " | ".join(f"`{n}` vs tuned: power, tracking" for n in names)
        + " |",
        "| --- | --- | " + " | ".join("---" for _ in names) + " |",
    ]
    for s in scenarios:
        rows = s["controllers"]
        tuned = rows["tuned"]
        cells = [
            f"{_fmt(_mean(tuned.get('avg_mech_power_w')))}<br>"
            f"{_fmt(_mean(tuned.get('tracking_rmse_rad')))}"
        ]
        for n in names:
            row = rows.get(n)
            cells.append(f"{change(row, 'avg_mech_power_w')}<br>{change(row, 'tracking_rmse_rad')}")
        lines.append(f"| {s['name']} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "Changes are paired over the same held-out seeds (mean difference over the tuned "
        "schedule's mean, 95% t-interval); below 0 is less.",
        "",
    ]
    fixed = set(headline_bullets.SUITE_FIXED)
    for n in names:
        if n in fixed:
            continue
        f = headline_bullets.suite_figures(dict(doc), n)
        share = f["gap_share"]
        gap = "no tuned-to-oracle gap" if share is None else f"closes {100 * share:.0f}% of the gap"
        cv = f["certificate_violations"]
        lines.append(
            f"- `{n}` ({f['label']}): less power than tuned at tracking within +5% in "
            f"{f['beats']} of {f['scenarios']} scenarios ({f['beats_ci']} with the interval "
            f"below 0); {gap}; {f['falls']} falls in {f['episodes']} episodes; "
            + ("certificate not counted." if cv is None else f"{cv} certificate violations.")
        )
    return "\n".join(lines)


def _num(x: Any) -> float:
    try:
        v = float(x)
    except (TypeError, ValueError):
        return math.nan
    return v


def _fmt(x: Any) -> str:
    v = _num(x)
    if math.isnan(v):
        return "-"
    if math.isinf(v):
        return "inf" if v > 0 else "-inf"
    a = abs(v)
    if a != 0 and (a < 1e-3 or a >= 1e5):
        return f"{v:.3e}"
    return f"{v:.4g}"


def _stat(s: Any) -> str:
    if not _is_stat(s):
        return "-"
    lo, hi = s.get("ci_low"), s.get("ci_high")
    if lo is None or hi is None:
        return _fmt(s["mean"])
    return f"{_fmt(s['mean'])} [{_fmt(lo)}, {_fmt(hi)}]"


def relative_change(value: Any, baseline: Any) -> float:
    """``(value - baseline) / |baseline|`` of two means; ``nan`` where undefined."""
    v, b = _num(value), _num(baseline)
    if not (math.isfinite(v) and math.isfinite(b)) or b == 0:
        return math.nan
    return (v - b) / abs(b)


def _pct(x: float) -> str:
    return "-" if math.isnan(x) else f"{100 * x:+.1f} %"


def _metrics(rows: Mapping[str, Mapping[str, Any]]) -> list[str]:
    seen = {m for r in rows.values() for m, s in r.items() if _is_stat(s)}
    return [m for m in METRIC_ORDER if m in seen] + sorted(seen - set(METRIC_ORDER))


def table_markdown(table: ControllerTable) -> str:
    """Means with 95% CIs per controller, then the relative changes against the baselines."""
    metrics = _metrics(table.rows)
    lines = [
        "| controller | " + " | ".join(f"`{m}`" for m in metrics) + " |",
        "| --- | " + " | ".join("---" for _ in metrics) + " |",
    ]
    for name, row in table.rows.items():
        lines.append(f"| {name} | " + " | ".join(_stat(row.get(m)) for m in metrics) + " |")
    for base in BASELINES:
        if base not in table.rows:
            continue
        others = [n for n in table.rows if n != base]
        if not others:
            continue
        lines += ["", f"Relative change of the means against `{base}`:", ""]
        lines.append("| controller | " + " | ".join(f"`{m}`" for m in metrics) + " |")
        lines.append("| --- | " + " | ".join("---" for _ in metrics) + " |")
        b = table.rows[base]
        for n in others:
            cells = [
                _pct(relative_change(_mean(table.rows[n].get(m)), _mean(b.get(m)))) for m in metrics
            ]
            lines.append(f"| {n} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


#: Most rows a records table shows; the rest are counted, not dropped silently.
MAX_RECORDS = 60


def _record_cell(v: Any) -> str:
    if isinstance(v, Mapping) and "mean" in v:
        if v.get("ci_low") is not None and v.get("ci_high") is not None:
            return f"{_fmt(v['mean'])} [{_fmt(v['ci_low'])}, {_fmt(v['ci_high'])}]"
        if v.get("min") is not None and v.get("max") is not None:
            return f"{_fmt(v['mean'])} ({_fmt(v['min'])}..{_fmt(v['max'])})"
        return _fmt(v["mean"])
    if isinstance(v, bool) or v is None:
        return str(v).lower() if v is not None else "-"
    if isinstance(v, int | float):
        return _fmt(v)
    if isinstance(v, str):
        return v.replace("|", "\\|")
    text = json.dumps(v, separators=(",", ":"))
    return (text if len(text) <= 60 else text[:57] + "...").replace("|", "\\|")


def records_markdown(rows: list[Mapping[str, Any]]) -> str:
    """A list of flat-ish records as one Markdown table (columns in first-seen order)."""
    cols: list[str] = []
    for r in rows:
        cols += [k for k in r if k not in cols]
    lines = [
        "| " + " | ".join(f"`{c}`" for c in cols) + " |",
        "| " + " | ".join("---" for _ in cols) + " |",
    ]
    for r in rows[:MAX_RECORDS]:
        lines.append("| " + " | ".join(_record_cell(r.get(c)) for c in cols) + " |")
    if len(rows) > MAX_RECORDS:
        lines += ["", f"*{len(rows) - MAX_RECORDS} more rows in the file.*"]
    return "\n".join(lines)


def _mean(s: Any) -> Any:
    return s.get("mean") if _is_stat(s) else None


def _policy_names(rows: Mapping[str, Any]) -> list[str]:
    names = [n for n in rows if n not in BASELINES]
    return sorted(names, key=lambda n: (not n.lower().startswith("sac"), n))


#: The two settings of the protocol, in column order.
SETTINGS = ("paper", "feedforward")


def _setting(f: ResultFile) -> str:
    """``"feedforward"`` when the file's setting has a feedforward, else ``"paper"``."""
    setting = f.protocol.get("setting")
    ff = setting.get("feedforward") if isinstance(setting, Mapping) else None
    return "feedforward" if ff else "paper"


def claims_markdown(
    files: list[ResultFile], extra: list[tuple[str, str, float, str]] | None = None
) -> str:
    """The paper's claims beside every measured policy-versus-``hand`` change.

    One column per setting (the paper's, without feedforward, and the feedforward one), each
    ranked best (largest reduction) first. ``extra`` adds ``(setting, metric, change, text)``
    entries that no controller table holds (a shipped policy's own result, a policy whose
    ``hand`` baseline lives in another file of the same protocol).
    """
    lines = [
        "| claim (paper, vs fixed-gain PID) | paper | ours, paper setting (no feedforward): "
        "policy vs `hand`, best first | ours, feedforward setting: policy vs `hand`, best first |",
        "| --- | --- | --- | --- |",
    ]
    for label, key, paper in CLAIMS:
        found: dict[str, list[tuple[float, str]]] = {s: [] for s in SETTINGS}
        for f in files:
            main = [t for t in f.tables if t.where in MAIN_TABLES] or list(f.tables)
            for t in main:
                if "hand" not in t.rows:
                    continue
                for pol in _policy_names(t.rows):
                    rel = relative_change(
                        _mean(t.rows[pol].get(key)), _mean(t.rows["hand"].get(key))
                    )
                    if not math.isnan(rel):
                        where = "" if t.where == "controllers" else f", {t.where}"
                        found[_setting(f)].append((rel, f"{pol}: {_pct(rel)} (`{t.file}`{where})"))
        for setting, metric, rel, text in extra or ():
            if metric == key and not math.isnan(rel):
                found[setting].append((rel, text))
        cells = []
        for s in SETTINGS:
            ranked = sorted(found[s], key=lambda item: item[0])
            cells.append(
                "<br>".join(f"{i}. {text}" for i, (_, text) in enumerate(ranked, 1))
                or f"**{NOT_MEASURED}**"
            )
        lines.append(f"| {label} (`{key}`) | {paper} | {cells[0]} | {cells[1]} |")
    curves = [
        f.path for f in files if any(k in f.keys for k in ("learning_curves", "sample_efficiency"))
    ]
    ours = ", ".join(f"`{c}`" for c in curves) if curves else f"**{NOT_MEASURED}**"
    lines.append(f"| Sample efficiency | {SAMPLE_EFFICIENCY} | {ours} | |")
    return "\n".join(lines)


def _headline(root: Path) -> tuple[list[str], list[tuple[str, str, float, str]]]:
    """The latest round's table and the claim entries of :mod:`docs_headline` (none when its
    files are absent, as in a results folder of a test)."""
    try:
        import docs_headline

        rows = docs_headline.headline_rows(root)
    except (OSError, KeyError, ImportError):
        return [], []
    extra = []
    for r in rows:
        h = r["headline"]
        if h.kind == "multi-seed mean" and h.file == h.baselines:
            continue  # its file has `hand`: already in the controller tables
        if h.kind == "shipped policy":
            name = f"shipped `{h.shipped.rsplit('/', 1)[-1].removesuffix('.zip')}`"
            tag = "one policy's own result, not a mean"
        else:
            name, tag = h.key, f"3-seed mean; `hand` of `data/results/{h.baselines}`"
        for m, (change, _) in r["relative"]["hand"].items():
            text = f"{name} ({tag}): {change:+.1f} % (`data/results/{h.file}`)"
            extra.append((h.setting, m, change / 100, text))
    table = [
        "## Latest round: multi-seed means and the shipped policies",
        "",
        "A multi-seed row is the mean over the training seeds (each policy evaluated on the same "
        "held-out episodes); a shipped-policy row is that one policy's own result, the file in "
        "`data/policies/` (tied to its seed by the SHA-256 of the zip its ONNX bundle was "
        "converted from).",
        "",
        *docs_headline.headline_table(rows),
        "",
    ]
    return table, extra


def reproduction_markdown(results_dir: Path, root: Path) -> str:
    """The generated part of the reproduction page."""
    files = load_results(results_dir, root)
    rel_dir = results_dir.relative_to(root) if results_dir.is_relative_to(root) else results_dir
    headline, extra = _headline(root) if files else ([], [])
    out = [*headline, "## The claims beside our numbers", "", claims_markdown(files, extra), ""]
    if not files:
        out += [
            '!!! warning "Nothing measured yet"',
            f"    `{rel_dir}/` holds no results file yet: every number of ours above is "
            "missing, not zero. The evaluation (`sacpid evaluate`) writes its JSON there; "
            "this page shows it as soon as it is committed.",
            "",
        ]
        return "\n".join(out)
    out += ["## Measured results", ""]
    for f in files:
        out += [f"### `{f.path}`", ""]
        if f.error:
            out += [f'!!! failure "{f.error}"', "", ""]
            continue
        if f.protocol:
            out += ["Protocol recorded in the file:", ""]
            out += [f"- `{k}`: `{json.dumps(v)}`" for k, v in f.protocol.items()]
            out.append("")
        if f.passed is not None:
            out += [f"Overall: **{'passed' if f.passed else 'FAILED'}**.", ""]
        if f.suite is not None:
            out += [suite_markdown(f.suite), ""]
        for t in f.tables:
            out += [f"**{t.where}** (mean [95% CI]):", "", table_markdown(t), ""]
        for key, rows in f.records.items():
            table = records_markdown(rows)
            if key == "summary":
                out += [
                    f"`{key}` ({len(rows)} rows; mean [95% CI] or mean (min..max)):",
                    "",
                    table,
                    "",
                ]
            else:
                out += [f'??? note "`{key}` ({len(rows)} rows)"', ""]
                out += [f"    {line}" if line else "" for line in table.splitlines()]
                out.append("")
        if not f.tables and not f.records and f.suite is None:
            keys = ", ".join(f"`{k}`" for k in f.keys)
            out += [f"No table found; top-level keys: {keys}.", ""]
        if f.provenance is not None:
            prov = json.dumps(f.provenance, indent=2, sort_keys=True)
            out += ['??? info "Provenance"', "    ```json"]
            out += [f"    {line}" for line in prov.splitlines()]
            out += ["    ```", ""]
        else:
            out += ["*No provenance recorded in this file.*", ""]
    return "\n".join(out)
