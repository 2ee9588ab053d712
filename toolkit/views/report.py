"""One self-contained HTML report of PID gains over a robot's plant families.

:func:`write_report` renders, per joint group, the plots of :mod:`~toolkit.views.plots` (Bode,
Nyquist,
sensitivity, step responses, margin maps) as PNG images embedded as base64 data URIs, and a
table of margins per operating point, worst first. The file has inline CSS and no external
resource, so it opens in any browser offline. It is written atomically (temporary file in the
same directory, then :func:`os.replace`).
"""

from __future__ import annotations

import base64
import datetime as _dt
import html
import io
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from toolkit._io import atomic_write_text
from toolkit._provenance import __version__
from toolkit.errors import ToolkitInputError
from toolkit.margins import Margins
from toolkit.pid import HAND_TUNED_GAINS, PIDConfig, validate_gains
from toolkit.plants import PlantFamilies, PlantFamily

__all__ = [
    "HAND_TUNED_GAINS",
    "SECTION_KINDS",
    "ReportResult",
    "margin_table_html",
    "margin_table_rows",
    "write_report",
]

#: Gains used on the real Solo12: Kp 3 N m/rad, Ki 0, Kd 0.3 N m s/rad.

#: Sections of every group, in order; their HTML ids are ``f"{group}-{kind}"``.
SECTION_KINDS = ("bode", "nyquist", "sensitivity", "step", "margin-map", "margins-table")

_TITLES = {
    "bode": "Bode plot of the loop",
    "nyquist": "Nyquist plot",
    "sensitivity": "Sensitivity |S| and complementary sensitivity |T|",
    "step": "Reference step responses",
    "margin-map": "Margin maps over Kp-Kd",
    "margins-table": "Margins per operating point (worst first)",
}


@dataclass(frozen=True)
class ReportResult:
    """What :func:`write_report` wrote: the path and the section ids, in order."""

    path: Path
    sections: tuple[str, ...]


def write_report(
    robot: Any,
    families: PlantFamilies | Mapping[str, PlantFamily],
    gains: Mapping[str, Sequence[float]] | Any,
    out_path: str | os.PathLike[str],
    config: PIDConfig | None = None,
    *,
    command: str | None = None,
    groups: Sequence[str] | None = None,
    map_points: int = 40,
    ms_limit: float | None = 2.0,
    step_amplitude: float = 0.1,
) -> ReportResult:
    """Write the HTML report of ``gains`` over ``families`` to ``out_path``.

    Parameters
    ----------
    robot : Robot or str
        The robot (its ``name`` is used) or its name.
    families : PlantFamilies
        From :func:`toolkit.plants.linearize`.
    gains : mapping or gain set
        ``{group: (kp, ki, kd)}``, or a gain set (any object with ``robot``, ``groups``,
        ``bounds``, ``nominal`` and ``hand_tuned``): its nominal gains are analysed and its
        certified box is drawn on the margin maps.
    out_path : path
        The HTML file; its parent directory is created.
    config : PIDConfig, optional
        Defaults to the families' sample time, a 200 Hz derivative filter and one sample of
        delay.
    command : str, optional
        The command line recorded in the header.
    groups : sequence of str, optional
        Only these groups (default: every group of ``families``).
    map_points : int
        Margin-map grid size per axis.
    ms_limit : float or None
        The Ms limit drawn on the Nyquist and sensitivity plots.
    step_amplitude : float
        Reference step size in rad.

    Returns
    -------
    ReportResult

    Examples
    --------
    >>> from toolkit.plants import JointPlant
    >>> fam = PlantFamily("KFE", (JointPlant("KFE", "j", "swing", 1e-3, 0.0, 1e-3, 3.6e-4,
    ...                                      1e-3),), 1e-3)
    >>> import tempfile, pathlib
    >>> out = pathlib.Path(tempfile.mkdtemp()) / "r.html"
    >>> res = write_report("toy", {"KFE": fam}, {"KFE": (3.0, 0.0, 0.3)}, out, map_points=4)
    >>> res.sections[:2], out.exists()
    (('KFE-bode', 'KFE-nyquist'), True)
    """
    from toolkit.views import plots

    robot_name = robot if isinstance(robot, str) else getattr(robot, "name", str(robot))
    selected = list(groups) if groups is not None else list(families)
    per_group, gain_set = _resolve_gains(robot_name, selected, families, gains)
    if int(map_points) != map_points or map_points < 2:
        raise ToolkitInputError(f"map_points must be an integer >= 2, got {map_points}")

    body: list[str] = []
    sections: list[str] = []
    for group in selected:
        fam = families[group]
        g, box, hand = per_group[group]
        cfg = config or PIDConfig(dt=fam.dt)
        m = plots.family_loop_margins(g[None, :], fam, cfg)[0]
        worst = m.worst(axis=-1)
        figs = {
            "bode": plots.bode_plot(plots.bode_response(g, fam, cfg)),
            "nyquist": plots.nyquist_plot(plots.nyquist_response(g, fam, cfg, ms_limit=ms_limit)),
            "sensitivity": plots.sensitivity_plot(
                plots.sensitivity_response(g, fam, cfg, ms_limit=ms_limit)
            ),
            "step": plots.step_plot(plots.step_response(g, fam, cfg, amplitude=step_amplitude)),
        }
        kp_hi, kd_hi = _map_extent(g, box, hand)
        mm = plots.margin_map_response(
            fam,
            g[1],
            (0.0, kp_hi),
            (0.0, kd_hi),
            cfg,
            n=int(map_points),
            box=box,
            nominal=g,
            hand_tuned=hand,
        )
        figs["margin-map"] = plots.margin_map_plot(mm)
        parts = [
            f'<section class="group" id="{_e(group)}">',
            f"<h2>Group {_e(group)}</h2>",
            f"<p>{len(fam)} plants. Gains Kp {g[0]:g} N m/rad, Ki {g[1]:g} N m/(rad s), "
            f"Kd {g[2]:g} N m s/rad. Worst over the family: GM "
            f"{_cell(worst.gain_margin_db, 2)} dB, PM {_cell(worst.phase_margin_deg, 1)} deg, "
            f"Ms {_cell(worst.ms, 2)}, closed loop "
            f"{'stable for every plant' if bool(worst.stable) else '<b>UNSTABLE</b> for some'}"
            f".</p>",
        ]
        for kind in SECTION_KINDS:
            sid = f"{group}-{kind}"
            sections.append(sid)
            parts.append(f'<div class="section" id="{_e(sid)}"><h3>{_TITLES[kind]}</h3>')
            if kind == "margins-table":
                parts.append(margin_table_html(fam, m))
            else:
                parts.append(f'<img alt="{_e(sid)}" src="{_png_uri(figs[kind])}">')
                if kind == "margin-map":
                    parts.append(_map_caption(box))
            parts.append("</div>")
        parts.append("</section>")
        body.append("\n".join(parts))

    plant_hash = families.hash() if hasattr(families, "hash") else "-"
    header = _header(robot_name, command, plant_hash, gain_set, selected)
    doc = _PAGE.format(
        title=_e(f"sac-pid report: {robot_name}"), header=header, body="\n".join(body)
    )
    path = Path(out_path)
    atomic_write_text(path, doc)
    return ReportResult(path, tuple(sections))


def margin_table_rows(family: PlantFamily, m: Margins) -> list[dict[str, Any]]:
    """One dict per plant (margins of shape (M,)), worst first: unstable, then largest Ms.

    Examples
    --------
    >>> from toolkit.plants import JointPlant
    >>> from toolkit.views.plots import family_loop_margins
    >>> fam = PlantFamily("g", (JointPlant("g", "j", "op", 1e-3, 0.0, 1e-3, 3.6e-4, 1e-3),), 1e-3)
    >>> rows = margin_table_rows(fam, family_loop_margins(np.array([[3, 0, .3]]), fam)[0])
    >>> rows[0]["operating_point"], rows[0]["stable"]
    ('op', True)
    """
    recs = m.to_records()
    if len(recs) != len(family):
        raise ToolkitInputError(f"{len(recs)} margin records for {len(family)} plants")
    rows = [
        {
            "joint": p.joint,
            "operating_point": p.operating_point,
            "inertia": p.inertia,
            "stiffness": p.stiffness,
            **r,
        }
        for p, r in zip(family, recs, strict=True)
    ]
    rows.sort(key=lambda r: (r["stable"], -np.nan_to_num(r["ms"], nan=np.inf)))
    return rows


def margin_table_html(family: PlantFamily, m: Margins) -> str:
    """The margins of every plant of ``family`` as an HTML table, worst first."""
    head = (
        "<tr><th>joint</th><th>operating point</th><th>J (kg m²)</th><th>k (N m/rad)</th>"
        "<th>GM (dB)</th><th>PM (deg)</th><th>delay margin (ms)</th><th>Ms</th><th>Mt</th>"
        "<th>ω<sub>c</sub> (rad/s)</th><th>stable</th></tr>"
    )
    lines = [f'<table class="margins"><thead>{head}</thead><tbody>']
    for r in margin_table_rows(family, m):
        cls = ' class="bad"' if not r["stable"] else ""
        lines.append(
            f"<tr{cls}><td>{_e(r['joint'])}</td><td>{_e(r['operating_point'])}</td>"
            f"<td>{r['inertia']:.3e}</td><td>{r['stiffness']:.3g}</td>"
            f"<td>{_cell(r['gain_margin_db'], 2)}</td><td>{_cell(r['phase_margin_deg'], 1)}</td>"
            f"<td>{_cell(r['delay_margin_s'] * 1e3, 2)}</td><td>{_cell(r['ms'], 2)}</td>"
            f"<td>{_cell(r['mt'], 2)}</td><td>{_cell(r['gain_crossover_rad_s'], 1)}</td>"
            f"<td>{'yes' if r['stable'] else 'NO'}</td></tr>"
        )
    lines.append("</tbody></table>")
    return "\n".join(lines)


# ----------------------------------------------------------------------------- helpers


def _is_gain_set(obj: Any) -> bool:
    return all(hasattr(obj, a) for a in ("bounds", "nominal", "hand_tuned", "groups"))


def _resolve_gains(robot_name, selected, families, gains):
    out: dict[str, tuple[np.ndarray, Any, np.ndarray]] = {}
    if _is_gain_set(gains):
        gs_robot = getattr(gains, "robot", robot_name)
        if gs_robot != robot_name:
            raise ToolkitInputError(f"the gain set is for robot {gs_robot!r}, not {robot_name!r}")
        for group in selected:
            families[group]  # unknown group -> ToolkitInputError
            if group not in gains.nominal:
                raise ToolkitInputError(f"the gain set has no group {group!r}")
            lo, hi = (np.asarray(b, float) for b in gains.bounds[group])
            out[group] = (
                _triple(gains.nominal[group], group),
                (lo, hi),
                _triple(
                    gains.hand_tuned[group] if group in gains.hand_tuned else HAND_TUNED_GAINS,
                    group,
                ),
            )
        return out, gains
    if not isinstance(gains, Mapping):
        raise ToolkitInputError("gains must be a {group: (kp, ki, kd)} mapping or a gain set")
    for group in selected:
        families[group]
        if group not in gains:
            raise ToolkitInputError(f"no gains given for group {group!r}")
        out[group] = (_triple(gains[group], group), None, np.array(HAND_TUNED_GAINS))
    return out, None


def _triple(values: Any, group: str) -> np.ndarray:
    g = np.asarray(values, dtype=float).ravel()
    if g.shape != (3,):
        raise ToolkitInputError(f"gains of group {group} must be (kp, ki, kd), got {values!r}")
    return validate_gains(g, f"gains of group {group}")


def _map_extent(g, box, hand) -> tuple[float, float]:
    kps = [g[0], hand[0]] + ([box[1][0]] if box is not None else [])
    kds = [g[2], hand[2]] + ([box[1][2]] if box is not None else [])
    kp_hi, kd_hi = 2.0 * max(kps), 2.0 * max(kds)
    return (kp_hi if kp_hi > 0 else 10.0), (kd_hi if kd_hi > 0 else 1.0)


def _map_caption(box) -> str:
    text = (
        "Worst case over every plant of the group. Hatched: closed loop unstable for at least "
        "one plant. A negative gain margin (red) is a gain-reduction margin: with an "
        "open-loop-unstable plant (negative stance stiffness) the loop tolerates only that "
        "much less gain. Star: analysed (nominal) gains; cross: hand-tuned gains"
    )
    if box is not None:
        lo, hi = box
        text += (
            f"; cyan rectangle: certified box Kp {lo[0]:g}..{hi[0]:g}, Ki {lo[1]:g}.."
            f"{hi[1]:g}, Kd {lo[2]:g}..{hi[2]:g}"
        )
    return f'<p class="caption">{text}.</p>'


def _header(robot_name, command, plant_hash, gain_set, groups) -> str:
    date = _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M:%S UTC")
    rows = [
        ("robot", robot_name),
        ("toolkit version", f"sac-pid-toolkit {__version__}"),
        ("command", command or "toolkit.views.report.write_report"),
        ("date", date),
        ("plant hash", plant_hash),
        (
            "gains",
            "gain set (nominal gains, certified box)"
            if gain_set is not None
            else "given per group",
        ),
    ]
    gs_hash = getattr(gain_set, "plant_hash", None)
    if gs_hash is not None:
        rows.append(("gain-set plant hash", str(gs_hash)))
    table = "".join(f"<tr><th>{_e(k)}</th><td><code>{_e(str(v))}</code></td></tr>" for k, v in rows)
    nav = " · ".join(f'<a href="#{_e(g)}">{_e(g)}</a>' for g in groups)
    return (
        f'<header id="provenance"><h1>PID stability report: {_e(robot_name)}</h1>'
        f'<table class="prov">{table}</table><nav>Groups: {nav}</nav></header>'
    )


def _png_uri(fig, dpi: int = 90) -> str:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode("ascii")


def _cell(x: Any, digits: int) -> str:
    v = float(np.asarray(x))
    if math.isnan(v):
        return "-"
    if math.isinf(v):
        return "∞" if v > 0 else "-∞"
    return f"{v:.{digits}f}"


def _e(s: str) -> str:
    return html.escape(str(s), quote=True)


_PAGE = """<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{title}</title>
<style>
body {{ font-family: sans-serif; margin: 1.5em auto; max-width: 1150px; color: #222; }}
h1 {{ font-size: 1.5em; }} h2 {{ border-bottom: 2px solid #888; margin-top: 2em; }}
h3 {{ font-size: 1.05em; margin-bottom: 0.3em; }}
table {{ border-collapse: collapse; font-size: 0.85em; }}
th, td {{ border: 1px solid #ccc; padding: 2px 6px; text-align: right; }}
table.prov th, table.prov td {{ text-align: left; }}
table.margins {{ display: block; max-height: 420px; overflow-y: auto; }}
tr.bad td {{ background: #fdd; }}
img {{ max-width: 100%; }} .caption {{ font-size: 0.85em; color: #555; }}
</style></head>
<body>
{header}
{body}
</body></html>
"""
