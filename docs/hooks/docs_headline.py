"""The headline results: the README's "Results so far", generated from ``data/``.

Every number of that section is read here from a committed file (``data/results/*.json``,
``data/gainsets/solo12.json``), so the README cannot drift from the results:
``tests/test_docs.py`` regenerates the section and fails when the README's copy differs.
A *multi-seed mean* (the policies of 3 training seeds, each evaluated on the same held-out
episodes) and a *shipped policy's own result* (one of those seeds, the file in
``data/policies/``) are separate rows with separate labels; a shipped policy is tied to its
seed by the SHA-256 of the zip it was converted from (each ONNX bundle's manifest records it,
and the bundle's actor must match its manifest), so a re-shipped policy that is not that seed
fails the build.

The evaluation suite (issue 17) has its bullet when a suite result exists: every
``data/results/suite_*.json`` (:data:`SUITE_PATTERN`, written by ``sacpid evaluate --suite ...
--json data/results/suite_SETTING.json``) gets one, per policy of the file
(:func:`suite_lines`); without such a file the section has none.

Run ``python docs/hooks/docs_headline.py --write README.md`` to regenerate the section in place.
"""

from __future__ import annotations

import argparse
import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from headline_bullets import (
    SUITE_PATTERN,
    _change,
    _pct,
    _seeds,
    battery_lines,
    go1_lines,
    suite_figures,
    suite_lines,
)

__all__ = [
    "BEGIN",
    "END",
    "HEADLINES",
    "SUITE_PATTERN",
    "Headline",
    "current_section",
    "headline_rows",
    "headline_table",
    "readme_section",
    "replace_section",
    "suite_figures",
    "suite_lines",
]

BEGIN = "<!-- results:begin (generated from data/ by docs/hooks/docs_headline.py) -->"
END = "<!-- results:end -->"
#: Protocol keys that must agree between a policy's file and the file of its baselines.
PROTOCOL = ("eval_seeds", "episodes_per_terrain", "terrain_levels", "episode_seconds", "setting")
METRICS = ("avg_mech_power_w", "tracking_rmse_rad", "cot")


@dataclass(frozen=True)
class Headline:
    """One row: a controller (or one seed of it) of a results file, against its baselines."""

    setting: str
    label: str
    kind: str  # "multi-seed mean" or "shipped policy"
    file: str  # under data/results/
    key: str  # a ``controllers`` key, or a ``per_seed`` key for one policy
    baselines: str  # the file holding ``hand`` (and ``tuned``), same protocol
    shipped: str | None = None  # data/policies/X (bundle) that must be this seed's policy


HEADLINES: tuple[Headline, ...] = (
    Headline(
        "paper",
        "SAC, 20% delta bound, 24k steps",
        "multi-seed mean",
        "rl_eval_paper_scheduled_delta20.json",
        "sac_delta20",
        "rl_eval_paper_scheduled_delta20.json",
    ),
    Headline(
        "paper",
        "shipped `sac_paper` (training seed 1 of the row above)",
        "shipped policy",
        "rl_eval_paper_scheduled_delta20.json",
        "sac_delta20/seed1",
        "rl_eval_paper_scheduled_delta20.json",
        "data/policies/sac_paper",
    ),
    Headline(
        "feedforward",
        "SAC, tuned start, 20% delta bound, `w_power` 1, 48k steps",
        "multi-seed mean",
        "rl_eval_ff_tunedinit_48k.json",
        "sac_tunedinit_48k",
        "rl_eval_ff_tunedinit_48k.json",
    ),
    Headline(
        "feedforward",
        "shipped `sac_ff` (training seed 2 of the row above)",
        "shipped policy",
        "rl_eval_ff_tunedinit_48k.json",
        "sac_tunedinit_48k/seed2",
        "rl_eval_ff_tunedinit_48k.json",
        "data/policies/sac_ff",
    ),
    Headline(
        "feedforward",
        "the same 3 seeds on fresh held-out seeds (confirmation)",
        "multi-seed mean",
        "rl_eval_ff_tunedinit_48k_confirm.json",
        "sac_tunedinit_48k",
        "rl_eval_ff_tunedinit_48k_confirm.json",
    ),
)


def headline_rows(root: Path) -> list[dict[str, Any]]:
    """The values of every :data:`HEADLINES` row, read from ``root/data``.

    Raises ``ValueError`` when a row's files disagree on the protocol or a shipped zip is not
    the seed it is said to be.
    """
    out = []
    for h in HEADLINES:
        doc = _load(root, h.file)
        base = _load(root, h.baselines)
        prov, bprov = doc.get("provenance", {}), base.get("provenance", {})
        for k in PROTOCOL:
            if prov.get(k) != bprov.get(k):
                raise ValueError(f"{h.file} and {h.baselines} differ in {k}")
        one = "/" in h.key
        row = (doc["per_seed"] if one else doc["controllers"])[h.key]
        if h.shipped is not None:
            policy = prov["policies"][h.key]["path"]
            if _policy_sha(root / h.shipped) != _policy_sha(root / policy):
                raise ValueError(f"{h.shipped} is not {policy} evaluated in {h.file}")
        n_seeds = None if one else sum(k.startswith(h.key + "/") for k in doc.get("per_seed", {}))
        over_seeds = {} if one else doc.get("relative_change_over_seeds", {}).get(h.key, {})
        rel: dict[str, dict[str, Any]] = {}
        for b in ("hand", "tuned"):
            if b not in base["controllers"]:
                continue
            rel[b] = {}
            for m in METRICS:
                stat = over_seeds.get(f"vs_{b}", {}).get(m) if h.file == h.baselines else None
                change = _change(row[m]["mean"], base["controllers"][b][m]["mean"])
                rel[b][m] = (change, stat)
        out.append(
            {
                "headline": h,
                "values": {m: row[m] for m in METRICS},
                "relative": rel,
                "n_seeds": n_seeds,
                "eval_seeds": prov.get("eval_seeds"),
                "episodes": prov.get("episodes_per_terrain"),
                "hand": {m: base["controllers"]["hand"][m]["mean"] for m in METRICS},
                "tuned": {m: base["controllers"]["tuned"][m]["mean"] for m in METRICS}
                if "tuned" in base["controllers"]
                else None,
            }
        )
    return out


def readme_section(root: Path) -> str:
    """The README's results section (between :data:`BEGIN` and :data:`END`, both included)."""
    gs = _load(root, "../gainsets/solo12.json")
    spec = gs["spec"]
    plants = sorted({gs["evidence"][g]["plants"] for g in gs["groups"]})
    nominal = ", ".join(
        f"{g} {'/'.join(f'{x:.3g}' for x in gs['nominal'][g])}" for g in gs["groups"]
    )
    hand_in = all(
        all(
            lo <= x <= hi
            for x, lo, hi in zip(gs["hand_tuned"][g], b["lower"], b["upper"], strict=True)
        )
        for g, b in gs["bounds"].items()
    )
    svm = _load(root, "sim_vs_model.json")
    checks = svm["summary"]
    fixed = {
        r["gains"]: r
        for r in _load(root, "fixed_gain_baseline.json")["summary"]
        if r["terrain"] == "flat"
    }
    fprov = _load(root, "fixed_gain_baseline.json")["provenance"]

    def fx(name: str) -> str:
        r = fixed[name]
        return (
            f"{r['avg_mech_power_w']['mean']:.2f} W mechanical, "
            f"{r['tracking_rmse_rad']['mean']:.3f} rad RMSE, {r['distance_m']['mean']:.2f} m, "
            f"{r['falls']} falls"
        )

    lines = [
        BEGIN,
        "## Results so far (honest, scaled down)",
        "",
        "Generated from the files of `data/` (protocol in `data/results/README.md`; the docs'",
        "Reproduction page puts them beside the paper's claims). Regenerate with",
        "`python docs/hooks/docs_headline.py --write README.md`; `tests/test_docs.py` fails when",
        "this section disagrees with the files.",
        "",
        f"- **Certified gain set** (`data/gainsets/solo12.json`, spec GM "
        f"{spec['min_gain_margin_db']:g} dB, PM {spec['min_phase_margin_deg']:g} deg, "
        f"Ms {spec['max_ms']:g}, delay margin {1e3 * spec['min_delay_margin_s']:g} ms, over "
        f"{'/'.join(str(p) for p in plants)} plants per group): margin-optimal nominal gains "
        f"{nominal} (Kp/Ki/Kd); the hand-tuned gains lie "
        f"{'inside' if hand_in else 'outside'} the certified boxes.",
        *_switching_lines(root),
        f"- **Sim versus model** (`data/results/sim_vs_model.json`): "
        f"{sum(bool(c['passed']) for c in checks)} of {len(checks)} checks passed "
        f"(overall: {'passed' if svm['passed'] else 'FAILED'}).",
        f"- **Fixed gains in PyBullet** (`data/results/fixed_gain_baseline.json`, paper setting, "
        f"PID alone, flat, {fprov['seconds']:g} s, {len(fprov['seeds'])} seeds): hand "
        f"{fx('hand')}; certified nominal {fx('nominal')}.",
        "- **Constrained SAC** (latest round, follow-up 4 of `data/results/README.md`; held-out "
        "terrain seeds, 5 s episodes on flat, `rough:1`, `rough:2`):",
        "",
    ]
    rows = headline_rows(root)
    lines += headline_table(rows)
    base_rows = {}
    for r in rows:
        base_rows.setdefault((r["headline"].setting, r["headline"].baselines), r)
    lines += [
        "",
        "Baselines of those rows (`hand`: Kp 3, Kd 0.3; `tuned`: the best fixed "
        "schedule in the same gain set, `sacpid tune`):",
        "",
    ]
    for (setting, file), r in base_rows.items():
        tuned = r["tuned"]
        t = (
            f"; tuned {tuned['avg_mech_power_w']:.3f} W, {tuned['tracking_rmse_rad']:.4f} rad"
            if tuned
            else ""
        )
        lines.append(
            f"- {setting}, `{file}`: hand {r['hand']['avg_mech_power_w']:.3f} W, "
            f"{r['hand']['tracking_rmse_rad']:.4f} rad{t}."
        )
    lines += [
        "",
        "A multi-seed row is the mean over its training seeds, each policy evaluated on the",
        "same held-out episodes; a shipped-policy row is that one policy's result. Each row's",
        "baselines ran in the same evaluation as its policies (the same episodes). CoT_elec is",
        "the sourced actuator model's (`toolkit/data/robots.toml`, issue 16): these files were",
        "re-evaluated with it from the shipped ONNX bundles (follow-up 9 of",
        "`data/results/README.md`).",
        *go1_lines(root),
        *battery_lines(root),
        *suite_lines(root),
        END,
    ]
    return "\n".join(lines)


def headline_table(rows: list[dict[str, Any]]) -> list[str]:
    """The Markdown table of :func:`headline_rows` (one line each, header first)."""
    lines = [
        "| setting | policy | what the row is | P mech W | RMSE rad | CoT_elec | power vs hand | "
        "tracking vs hand | CoT_elec vs hand | power vs tuned | file |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        h = r["headline"]
        what = (
            f"mean of {r['n_seeds']} training seeds [95% interval over seeds]"
            if h.kind == "multi-seed mean"
            else f"one policy's own result (`{h.shipped}`), not a mean"
        )
        v = r["values"]
        rel = r["relative"]
        tuned = _pct(*rel["tuned"]["avg_mech_power_w"]) if "tuned" in rel else "-"
        lines.append(
            f"| {h.setting} | {h.label} | {what} | {_stat(v['avg_mech_power_w'], 3)} | "
            f"{v['tracking_rmse_rad']['mean']:.4f} | {v['cot']['mean']:.2f} | "
            f"{_pct(*rel['hand']['avg_mech_power_w'])} | "
            f"{_pct(*rel['hand']['tracking_rmse_rad'])} | {_pct(*rel['hand']['cot'])} | "
            f"{tuned} | `{h.file}` (seeds {_seeds(r['eval_seeds'])}, {r['episodes']} per "
            "terrain) |"
        )
    return lines


def replace_section(text: str, section: str) -> str:
    """``text`` with its :data:`BEGIN` .. :data:`END` block replaced by ``section``."""
    i, j = text.find(BEGIN), text.find(END)
    if i < 0 or j < i:
        raise ValueError("no generated results section (BEGIN/END markers) in the text")
    return text[:i] + section + text[j + len(END) :]


def current_section(text: str) -> str:
    """The :data:`BEGIN` .. :data:`END` block of ``text`` (markers included)."""
    i, j = text.find(BEGIN), text.find(END)
    if i < 0 or j < i:
        raise ValueError("no generated results section (BEGIN/END markers) in the text")
    return text[i : j + len(END)]


# ----------------------------------------------------------------------------- helpers


def _switching_lines(root: Path) -> list[str]:
    """One bullet per switching-certified gain set that exists: proven decay, box kept."""
    out = []
    for name in ("solo12_switching.json", "solo12_scheduled_switching.json"):
        path = root / "data" / "gainsets" / name
        if not path.is_file():
            continue
        gs = json.loads(path.read_text())
        certs = gs.get("switching_certificate") or {}
        if not certs:
            continue
        parts = []
        for g in gs["groups"]:
            c = certs[g]
            vol = c.get("search", {}).get("volume_fraction", {})
            phases = ("stance", "swing") if gs.get("schedule") else ("stance",)  # one box
            kept = "/".join(f"{100 * vol[ph]:.2g}%" for ph in phases if ph in vol)
            parts.append(f"{g} decay {c['decay_rate_per_sample']:.7f}/sample, box kept {kept}")
        plants = sorted({sum(len(v) for v in certs[g]["plants"].values()) for g in gs["groups"]})
        out.append(
            f"- **Switching-certified set** (`data/gainsets/{name}`, "
            f"{'stance/swing boxes' if gs.get('schedule') else 'one box per group'}, "
            f"{'/'.join(str(p) for p in plants)} plants per group, gains anywhere in the boxes "
            f"at every sample; volume kept of the margin-certified box"
            f"{', stance/swing' if gs.get('schedule') else ''}): " + "; ".join(parts) + "."
        )
    return out


def _load(root: Path, name: str) -> dict[str, Any]:
    return json.loads((root / "data" / "results" / name).resolve().read_text())


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _policy_sha(path: Path) -> str:
    """The SHA-256 of a policy's trained zip: the file's own, or the one its ONNX bundle's
    manifest records (a ``X.zip`` that is gone reads its bundle ``X/``), the bundle's actor
    checked against the manifest."""
    if not path.exists() and path.suffix == ".zip":
        path = path.with_suffix("")
    if not path.is_dir():
        return _sha(path)
    manifest = json.loads((path / "manifest.json").read_text())
    if _sha(path / "actor.onnx") != manifest["files"]["actor.onnx"]["sha256"]:
        raise ValueError(f"{path}/actor.onnx does not match its manifest")
    return str(manifest["policy"]["sha256"])


def _stat(s: dict[str, Any], digits: int) -> str:
    text = f"{s['mean']:.{digits}f}"
    if s.get("n", 0) and s.get("n") < 10 and s.get("ci_low") is not None:
        text += f" [{s['ci_low']:.{digits}f}, {s['ci_high']:.{digits}f}]"
    return text


def _main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--write", metavar="README", help="replace the section in this file")
    ap.add_argument("--root", default=str(Path(__file__).resolve().parents[2]))
    args = ap.parse_args()
    section = readme_section(Path(args.root))
    if args.write:
        p = Path(args.write)
        p.write_text(replace_section(p.read_text(), section))
    else:
        print(section)
    return 0


if __name__ == "__main__":
    raise SystemExit(_main())
