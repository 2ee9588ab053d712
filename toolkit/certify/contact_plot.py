"""The contact certificate's plot: vertex spectral radii per payload and the LMI verdicts.

:func:`contact_plot` draws a :class:`~toolkit.certify.contact_certificate.ContactCertificate`
to a PNG carrying the run's provenance (its ``Description`` text chunk and a footer).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["contact_plot"]


def contact_plot(result: Any, path: str | Path, provenance: dict[str, Any]) -> Path:
    """Two panels: ``1 - radius`` at every vertex (log; at or below 0: not Schur stable), and
    ``1 - max_v ||A_v||_P`` of each switching check (filled: certified; a cross: not).

    Examples
    --------
    >>> import tempfile
    >>> from toolkit.certify.gainset import GainSet
    >>> from toolkit.certify.contact_certificate import contact_certificate
    >>> gs = GainSet.provisional("solo12", ("HAA", "HFE", "KFE"), lower=(3, 0, 0.3),
    ...                          upper=(3, 0, 0.3))
    >>> res = contact_certificate(gs, payloads=(0.0,), lmi_groups=(), all_groups=False)
    >>> contact_plot(res, Path(tempfile.mkdtemp()) / "c.png", {"command": "x"}).suffix
    '.png'
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from toolkit._io import atomic_write_figure

    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(10.5, 3.9))
    for k, (payload, rad) in enumerate(zip(result.payloads, result.radii, strict=True)):
        margin = 1.0 - rad[:-1]
        shown = np.where(margin > 0, margin, np.nan)
        ax0.plot(
            np.arange(margin.size),
            shown,
            ".",
            ms=2.5,
            color=f"C{k}",
            label=f"payload {100 * payload:.0f}%: worst {rad[:-1].max():.6f}",
        )
        bad = np.flatnonzero(margin <= 0)
        if bad.size:
            ax0.plot(
                bad,
                np.full(bad.size, np.nanmin(shown) if np.any(margin > 0) else 1e-9),
                "x",
                color=f"C{k}",
                label=f"payload {100 * payload:.0f}%: radius >= 1",
            )
    ax0.set_yscale("log")
    ax0.set_xlabel("vertex of the stance boxes (all groups)")
    ax0.set_ylabel("1 - closed-loop spectral radius")
    ax0.set_title("fixed gains on the contact model")
    ax0.grid(True, which="both", alpha=0.3)
    ax0.legend(fontsize=6)
    labels = []
    for i, v in enumerate(result.lmi):
        labels.append(f"{'+'.join(v.varying)} @{100 * v.payload:.0f}%")
        value = 1.0 - v.bound if v.bound is not None and v.bound < 1 else np.nan
        colour = "C2" if v.certified else "C3"
        if v.certified:
            ax1.plot(i, value, "o", color=colour)
        else:
            ax1.plot(i, value if np.isfinite(value) else 1e-7, "x", color=colour, ms=8)
    ax1.set_xticks(range(len(labels)), labels, rotation=60, ha="right", fontsize=6)
    ax1.set_yscale("log")
    ax1.set_ylabel("1 - max over vertices of ||A_v||_P")
    ax1.set_title("switching LMI (o certified, x not)")
    ax1.grid(True, which="both", alpha=0.3)
    footer = " | ".join(str(provenance.get(k)) for k in ("command", "toolkit_version", "date"))
    fig.text(0.01, 0.005, footer, fontsize=6, color="0.35")
    fig.tight_layout(rect=(0, 0.04, 1, 1))
    return atomic_write_figure(path, fig, provenance)
