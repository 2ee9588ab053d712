"""Loop analysis plots of a PID over a plant family: ``*_plot`` draws a ``*_response``.

The data come from :mod:`toolkit.views.responses` (re-exported here, so ``plots.bode_response`` and
``plots.bode_plot`` sit side by side in a notebook). Every ``*_plot`` function draws one of
those dataclasses on given axes (or a new figure) and returns the figure; it works in
notebooks as well as in :func:`toolkit.views.report.write_report`. Drawing uses the
non-interactive Agg backend when no backend was chosen; nothing here calls ``plt.show``.
"""

from __future__ import annotations

import math

import numpy as np

from toolkit.errors import ToolkitInputError

# The response API, importable from here too (documented in toolkit.views.responses), so that
# ``plots.bode_response`` and ``plots.bode_plot`` sit side by side in a notebook.
from toolkit.views.responses import (  # noqa: F401
    BodeData,
    MarginMapData,
    NyquistData,
    SensitivityData,
    StepData,
    bode_response,
    family_loop_margins,
    gain_margin_pair,
    margin_map_response,
    nyquist_response,
    representative_plants,
    sensitivity_response,
    step_response,
)

__all__ = [
    "bode_plot",
    "margin_map_plot",
    "nyquist_plot",
    "sensitivity_plot",
    "step_plot",
]

_GREY = "0.75"
_COLOURS = ("tab:blue", "tab:orange", "tab:red", "tab:green", "tab:purple")


# ----------------------------------------------------------------------------- plot


def bode_plot(data: BodeData, ax=None):
    """Magnitude and phase of the family with the crossovers and margins marked.

    ``ax`` is a pair of axes (magnitude, phase) or ``None`` for a new figure.
    """
    fig, (am, ap) = _axes(ax, 2, sharex=True, figsize=(7.5, 6.0))
    hz = data.omega
    for i in range(data.magnitude_db.shape[0]):
        am.semilogx(hz, data.magnitude_db[i], color=_GREY, lw=0.5, zorder=1)
        ap.semilogx(hz, data.phase_deg[i], color=_GREY, lw=0.5, zorder=1)
    for c, i in zip(_COLOURS, data.highlight, strict=False):
        am.semilogx(hz, data.magnitude_db[i], color=c, lw=1.6, label=data.labels[i], zorder=3)
        ap.semilogx(hz, data.phase_deg[i], color=c, lw=1.6, zorder=3)
        wc = float(data.margins.gain_crossover_rad_s[i])
        if np.isfinite(wc) and wc > 0:
            ph = np.interp(np.log(wc), np.log(hz), data.phase_deg[i])
            am.plot(wc, 0.0, "o", color=c, ms=5, zorder=4)
            ap.vlines(wc, -180.0, ph, color=c, lw=1.2, ls=":", zorder=4)
            ap.plot(wc, ph, "o", color=c, ms=5, zorder=4)
        wp = float(data.margins.phase_crossover_rad_s[i])
        if np.isfinite(wp) and wp > 0:
            mag = np.interp(np.log(wp), np.log(hz), data.magnitude_db[i])
            am.vlines(wp, mag, 0.0, color=c, lw=1.2, ls="--", zorder=4)
            am.plot(wp, mag, "s", color=c, ms=5, zorder=4)
    am.axhline(0.0, color="k", lw=0.8)
    ap.axhline(-180.0, color="k", lw=0.8, label="-180 deg")
    worst = data.margins.worst(axis=-1)
    am.set_title(
        f"Loop L = C P, Kp {data.gains[0]:.4g} Ki {data.gains[1]:.4g} Kd {data.gains[2]:.4g}\n"
        f"worst {_gm_text(data.upper_gm_db, data.lower_gm_db, worst.gain_margin_db)}, "
        f"PM {_num(worst.phase_margin_deg, 'deg')}",
        fontsize=9,
    )
    finite = data.magnitude_db[np.isfinite(data.magnitude_db)]
    if finite.size:
        am.set_ylim(max(finite.min(), -80.0) - 5, min(finite.max(), 80.0) + 5)
    am.set_ylabel("|L| (dB)")
    ap.set_ylabel("phase of L (deg)")
    ap.set_xlabel("frequency (rad/s)")
    ap.set_ylim(
        max(np.nanmin(data.phase_deg), -540.0) - 10, min(np.nanmax(data.phase_deg), 90) + 10
    )
    am.plot([], [], color=_GREY, lw=0.5, label=f"family ({data.magnitude_db.shape[0]} plants)")
    am.plot([], [], "ko", ms=4, label="gain crossover (PM)")
    am.plot([], [], "ks", ms=4, label="phase crossover (GM)")
    am.legend(fontsize=7, loc="lower left")
    for a in (am, ap):
        a.grid(True, which="both", lw=0.3)
    return fig


def nyquist_plot(data: NyquistData, ax=None, *, zoom: float = 3.0):
    """Nyquist curves zoomed around -1 with the unit circle and the worst-case Ms circle."""
    from matplotlib.patches import Circle

    fig, (a,) = _axes(ax, 1, figsize=(6.0, 6.0))
    for i in range(data.response.shape[0]):
        r = data.response[i]
        a.plot(r.real, r.imag, color=_GREY, lw=0.5, zorder=1)
    for c, i in zip(_COLOURS, data.highlight, strict=False):
        r = data.response[i]
        a.plot(r.real, r.imag, color=c, lw=1.6, label=data.labels[i], zorder=3)
        a.plot(r.real, -r.imag, color=c, lw=0.8, ls=":", zorder=2)
    a.add_patch(Circle((0, 0), 1.0, fill=False, ls="--", color="k", lw=0.8, label="|L| = 1"))
    if np.isfinite(data.circle_radius):
        a.add_patch(
            Circle(
                (-1, 0),
                data.circle_radius,
                fill=True,
                alpha=0.25,
                color="tab:red",
                label=f"worst Ms = {data.ms:.2f} (radius 1/Ms)",
            )
        )
    if data.ms_limit:
        a.add_patch(
            Circle(
                (-1, 0),
                1.0 / data.ms_limit,
                fill=False,
                color="tab:red",
                ls="-.",
                label=f"Ms limit {data.ms_limit:g}",
            )
        )
    a.plot(-1, 0, "k+", ms=10, mew=2)
    a.set_xlim(-1 - zoom / 1.5, -1 + zoom / 1.5)
    a.set_ylim(-zoom / 1.5, zoom / 1.5)
    a.set_aspect("equal")
    a.axhline(0, color="k", lw=0.4)
    a.axvline(0, color="k", lw=0.4)
    a.set_xlabel("Re L")
    a.set_ylabel("Im L")
    a.set_title("Nyquist (solid w > 0, dotted w < 0), zoomed around -1", fontsize=9)
    a.legend(fontsize=7, loc="upper left")
    a.grid(True, lw=0.3)
    return fig


def sensitivity_plot(data: SensitivityData, ax=None):
    """``|S|`` with the Ms limit line and ``|T|`` with the Mt limit line, each with its legend."""
    fig, (a_s, a_t) = _axes(ax, 2, sharex=True, figsize=(7.5, 6.0))
    panels = (
        (data.s_db, a_s, "|S|", "Ms", data.ms_limit),
        (data.t_db, a_t, "|T|", "Mt", data.mt_limit),
    )
    for key, a, name, peak_name, limit in panels:
        for i in range(key.shape[0]):
            a.semilogx(data.omega, key[i], color=_GREY, lw=0.5, zorder=1)
        for c, i in zip(_COLOURS, data.highlight, strict=False):
            a.semilogx(data.omega, key[i], color=c, lw=1.6, label=data.labels[i], zorder=3)
        a.axhline(0.0, color="k", lw=0.6)
        if limit:
            lim = 20 * math.log10(limit)
            a.axhline(
                lim,
                color="tab:red",
                ls="--",
                lw=1.0,
                label=f"{peak_name} limit {limit:g} ({lim:.1f} dB)",
            )
        peak = np.nanmax(np.where(np.isfinite(key), key, np.nan))
        a.set_ylabel(f"{name} (dB)")
        a.set_title(
            f"{name}: worst peak {peak_name} {10 ** (peak / 20):.2f} ({peak:.1f} dB)", fontsize=9
        )
        finite = key[np.isfinite(key)]
        if finite.size:
            top = max(min(finite.max(), 40), 20 * math.log10(limit) if limit else -np.inf)
            a.set_ylim(max(finite.min(), -60) - 3, top + 3)
        a.grid(True, which="both", lw=0.3)
        a.legend(fontsize=7, loc="lower right")
    a_t.set_xlabel("frequency (rad/s)")
    return fig


def step_plot(data: StepData, ax=None):
    """Joint angle and PID torque after a reference step, one line per representative plant."""
    fig, (ay, au) = _axes(ax, 2, sharex=True, figsize=(7.5, 5.5))
    t_ms = data.time * 1e3
    for c, i in zip(_COLOURS * 4, range(data.angle.shape[0]), strict=False):
        tag = "" if data.stable[i] else " (UNSTABLE)"
        y = np.clip(data.angle[i], -10 * abs(data.amplitude), 10 * abs(data.amplitude))
        ay.plot(t_ms, y, color=c, lw=1.4, label=data.labels[i] + tag)
        au.plot(t_ms, data.torque[i], color=c, lw=1.2)
    ay.axhline(data.amplitude, color="k", ls="--", lw=0.8, label="reference")
    ay.set_ylabel("joint angle (rad)")
    ay.set_title(
        f"Reference step of {data.amplitude:g} rad, Kp {data.gains[0]:g} Ki {data.gains[1]:g} "
        f"Kd {data.gains[2]:g} (derivative on measurement)",
        fontsize=9,
    )
    lim = 3 * abs(data.amplitude) if data.amplitude else 1.0
    top = min(np.nanmax(np.abs(data.angle)) * 1.1, lim) if data.angle.size else lim
    ay.set_ylim(-0.2 * top, max(top, abs(data.amplitude) * 1.2))
    au.set_ylabel("PID torque (N m)")
    au.set_xlabel("time (ms)")
    ay.legend(fontsize=7, loc="lower right")
    for a in (ay, au):
        a.grid(True, lw=0.3)
    return fig


def margin_map_plot(data: MarginMapData, ax=None):
    """Heatmaps of worst-case gain margin (dB) and phase margin (deg) over Kp-Kd.

    Unstable cells are left blank over a hatched background; the certified box is drawn as a
    rectangle, the nominal gains as a star and the hand-tuned gains as a cross. The spec's
    limits (``data.spec``) are contours; ``data.inset`` (a finer map around the box) is drawn
    as a zoomed inset axes labelled ``"certified-box inset"`` in each panel, its area marked
    on the main map.
    """
    fig, axes = _axes(ax, 2, figsize=(11.0, 5.4), ncols=2)
    spec = data.spec
    panels = (
        (
            data.gain_margin_db,
            "nearest gain margin (dB; < 0: gain reduction)",
            -20.0,
            20.0,
            "RdBu",
            "gm",
        ),
        (data.phase_margin_deg, "worst phase margin (deg)", 0.0, 90.0, "magma", "pm"),
    )
    for a, (vals, title, vmin, vmax, cmap, kind) in zip(axes, panels, strict=True):
        mesh = _draw_map(a, data, vals, vmin, vmax, cmap, kind, markers=True)
        fig.colorbar(mesh, ax=a, label=title)
        a.set_xlabel("Kp (N m/rad)")
        a.set_ylabel("Kd (N m s/rad)")
        a.set_title(f"{title} at Ki {data.ki:g}", fontsize=9)
        if data.inset is not None and data.box is not None:
            ins = a.inset_axes(_inset_bounds(a, data), zorder=6)
            ins.set_label("certified-box inset")
            inset_vals = data.inset.gain_margin_db if kind == "gm" else data.inset.phase_margin_deg
            _draw_map(ins, data.inset, inset_vals, vmin, vmax, cmap, kind, markers=False)
            ins.set_xlim(_edges(data.inset.kp)[[0, -1]])
            ins.set_ylim(_edges(data.inset.kd)[[0, -1]])
            ins.tick_params(labelsize=6)
            ins.set_title("zoom: certified box", fontsize=7, pad=2)
            a.indicate_inset_zoom(ins, edgecolor="k", alpha=0.8)
        handles, labels = a.get_legend_handles_labels()
        handles += _contour_handles(spec, kind)
        labels += [h.get_label() for h in _contour_handles(spec, kind)]
        a.legend(
            handles,
            labels,
            fontsize=7,
            loc="upper center",
            bbox_to_anchor=(0.5, -0.13),
            ncol=3,
            framealpha=0.85,
        )
    fig.tight_layout()
    return fig


def _draw_map(a, data: MarginMapData, vals, vmin, vmax, cmap, kind: str, *, markers: bool):
    """One heatmap with the hatched unstable background, the box, the markers and contours."""
    from matplotlib.patches import Rectangle

    ext = _edges(data.kp), _edges(data.kd)
    a.add_patch(
        Rectangle(
            (ext[0][0], ext[1][0]),
            ext[0][-1] - ext[0][0],
            ext[1][-1] - ext[1][0],
            facecolor="white",
            edgecolor="0.5",
            hatch="///",
            lw=0,
            zorder=0,
            label="unstable" if markers else None,
        )
    )
    shown = np.ma.masked_where(~data.stable | ~np.isfinite(np.nan_to_num(vals, posinf=vmax)), vals)
    mesh = a.pcolormesh(
        ext[0], ext[1], np.ma.clip(shown, vmin, vmax), cmap=cmap, vmin=vmin, vmax=vmax, zorder=1
    )
    if data.spec is not None:
        # |GM|: the signed nearest margin jumps from +x to -y where the nearer side changes,
        # which would draw spurious contours through +-limit.
        field = np.abs(data.gain_margin_db) if kind == "gm" else data.phase_margin_deg
        level = data.spec.min_gain_margin_db if kind == "gm" else data.spec.min_phase_margin_deg
        _contour(a, data, field, level, "lime", "-")
        _contour(a, data, data.ms, data.spec.max_ms, "k", ":")
    if data.box is not None:
        lo, hi = data.box
        a.add_patch(
            Rectangle(
                (lo[0], lo[2]),
                hi[0] - lo[0],
                hi[2] - lo[2],
                fill=False,
                edgecolor="cyan",
                lw=2.0,
                zorder=3,
                label=f"certified box (Ki {lo[1]:g}..{hi[1]:g})" if markers else None,
            )
        )
    if data.nominal is not None:
        a.plot(
            data.nominal[0],
            data.nominal[2],
            "*",
            color="white",
            mec="k",
            ms=14 if markers else 10,
            zorder=4,
            label="nominal" if markers else None,
        )
    if data.hand_tuned is not None and markers:
        a.plot(
            data.hand_tuned[0],
            data.hand_tuned[2],
            "X",
            color="tab:red",
            mec="k",
            ms=10,
            zorder=4,
            label="hand-tuned",
        )
    return mesh


def _contour(a, data: MarginMapData, field, level: float, colour: str, ls: str) -> None:
    z = np.where(data.stable & np.isfinite(field), field, np.nan)
    finite = z[np.isfinite(z)]
    # only a level the field crosses (matplotlib warns on a contour it cannot draw)
    if finite.size and finite.min() < level < finite.max() and min(z.shape) >= 2:
        a.contour(
            data.kp,
            data.kd,
            z,
            levels=[level],
            colors=colour,
            linestyles=ls,
            linewidths=1.3,
            zorder=2,
        )


def _contour_handles(spec, kind: str) -> list:
    from matplotlib.lines import Line2D

    if spec is None:
        return []
    own = (
        f"spec |GM| = {spec.min_gain_margin_db:g} dB"
        if kind == "gm"
        else f"spec PM = {spec.min_phase_margin_deg:g} deg"
    )
    return [
        Line2D([], [], color="lime", ls="-", lw=1.3, label=own),
        Line2D([], [], color="k", ls=":", lw=1.3, label=f"spec Ms = {spec.max_ms:g}"),
    ]


def _inset_bounds(a, data: MarginMapData) -> list[float]:
    """The axes-fraction bounds of the inset: the corner that hides fewest marked points."""
    kp_e, kd_e = _edges(data.kp), _edges(data.kd)
    pts = []
    if data.box is not None:
        lo, hi = data.box
        pts += [(lo[0], lo[2]), (hi[0], hi[2]), (lo[0], hi[2]), (hi[0], lo[2])]
    for g in (data.nominal, data.hand_tuned):
        if g is not None:
            pts.append((g[0], g[2]))
    frac = [
        ((x - kp_e[0]) / (kp_e[-1] - kp_e[0]), (y - kd_e[0]) / (kd_e[-1] - kd_e[0])) for x, y in pts
    ]
    w, h = 0.42, 0.42
    corners = [
        (1 - w - 0.02, 0.02),
        (1 - w - 0.02, 1 - h - 0.02),
        (0.02, 1 - h - 0.02),
        (0.02, 0.02),
    ]

    def hidden(c) -> int:
        return sum(
            c[0] - 0.05 <= x <= c[0] + w + 0.05 and c[1] - 0.05 <= y <= c[1] + h + 0.05
            for x, y in frac
        )

    x0, y0 = min(corners, key=hidden)
    return [x0, y0, w, h]


def _gm_text(upper, lower, nearest) -> str:
    """The family's worst gain margins, each side named: increase (> 0) and reduction (< 0)."""
    if upper is None or lower is None:
        return f"nearest GM {_num(nearest, 'dB')}"
    up = np.asarray(upper, float)
    lo = np.asarray(lower, float)
    up_w = math.nan if np.isnan(up).all() else float(np.nanmin(up))
    lo_w = math.nan if np.isnan(lo).all() else float(np.nanmax(lo))
    return f"GM up {_num(up_w, 'dB')}, GM down (gain reduction) {_num(lo_w, 'dB')}"


def _axes(ax, count: int, *, sharex: bool = False, figsize=(7, 5), ncols: int = 1):
    if ax is not None:
        axes = list(np.atleast_1d(ax).ravel())
        if len(axes) != count:
            raise ToolkitInputError(f"this plot needs {count} axes, got {len(axes)}")
        return axes[0].figure, axes
    from matplotlib.figure import Figure  # Agg canvas, no pyplot state, no show()

    fig = Figure(figsize=figsize, layout="constrained" if ncols == 1 else None)
    shape = (1, ncols) if ncols > 1 else (count, 1)
    grid = fig.subplots(*shape, sharex=sharex, squeeze=False).ravel()
    return fig, list(grid)


def _edges(centres: np.ndarray) -> np.ndarray:
    step = centres[1] - centres[0] if centres.size > 1 else 1.0
    return np.concatenate([centres - step / 2, centres[-1:] + step / 2])


def _num(x, unit: str) -> str:
    v = float(np.asarray(x))
    if math.isnan(v):
        return "-"
    if math.isinf(v):
        return "none" if v < 0 else "inf"
    return f"{v:.1f} {unit}"
