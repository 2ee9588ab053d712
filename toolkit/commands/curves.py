"""``sacpid curves``: sample efficiency of training runs (SAC against DDPG), seed by seed.

``sacpid curves --policy NAME=PATH ... [--window 5] [--threshold R] [--json FILE]
[--plot FILE.png]``. Each ``--policy`` is a policy zip with its training curve beside it
(``x.csv``) or a shipped policy bundle (``NAME/NAME.csv``); policies under one name are
training seeds. Prints, per name, the final and mean training return, the steps to reach the
threshold and the final training power, each with a 95% interval over the seeds; writes them
as JSON (key ``sample_efficiency``, with provenance) and the learning curves as a plot. See
:mod:`toolkit.rl.curves`.
"""

from __future__ import annotations

import argparse
import json
import math
import shlex
import sys

from toolkit.commands._common import outputs

__all__ = ["cmd_curves", "register"]

_COLUMNS = (
    ("final_return", "final return"),
    ("mean_return", "mean return"),
    ("steps_to_threshold", "steps to threshold"),
    ("final_power_w", "final power W"),
)


def register(subparsers) -> argparse.ArgumentParser:
    """Add the ``curves`` subcommand.

    Examples
    --------
    >>> p = argparse.ArgumentParser(); sub = p.add_subparsers(); _ = register(sub)
    >>> a = p.parse_args(["curves", "--policy", "sac=a.zip", "--policy", "ddpg=b.zip"])
    >>> a.policy, a.window, a.threshold
    (['sac=a.zip', 'ddpg=b.zip'], 5, None)
    """
    p = subparsers.add_parser(
        "curves",
        help="sample efficiency of training runs from their learning curves (SAC vs DDPG)",
        description="Final and mean training return, steps to a return threshold and final "
        "training power per algorithm, over its training seeds (95% intervals); the learning "
        "curves as a plot. Runs must share budget, reward and episode length.",
    )
    p.add_argument(
        "--policy", action="append", default=[], metavar="NAME=PATH", required=True,
        help="a policy zip with its training curve (x.csv beside x.zip) or a shipped policy "
        "bundle (NAME/NAME.csv); repeat per seed",
    )  # fmt: skip
    p.add_argument("--window", type=int, default=5, help="episodes averaged (5)")
    p.add_argument(
        "--threshold", type=float, default=None,
        help="return threshold (default: the lowest of the names' mean final returns)",
    )  # fmt: skip
    p.add_argument("--json", dest="json_out", metavar="FILE", help="write the results JSON here")
    p.add_argument("--plot", metavar="FILE", help="write the learning-curve plot (PNG) here")
    outputs(p, json_out="file", plot="file")
    p.set_defaults(handler=cmd_curves)
    return p


def cmd_curves(args: argparse.Namespace) -> int:
    """Handler of ``sacpid curves``; returns the exit status."""
    from toolkit._io import atomic_write_text, plain_json
    from toolkit._provenance import code_stamp
    from toolkit.rl.algorithms import policy_backend
    from toolkit.rl.curves import (
        learning_curve_plot,
        learning_curve_response,
        load_curves,
        sample_efficiency,
    )

    curves = load_curves(args.policy)
    result = sample_efficiency(curves, window=args.window, threshold=args.threshold)
    print_efficiency(result)
    argv = sys.argv[1:] if sys.argv[1:2] == ["curves"] else ["curves", "..."]
    provenance = {
        "command": shlex.join(["sacpid", *argv]),
        "policies": {
            c.label: {
                "path": spec.partition("=")[2],
                "algo": c.meta.get("algo"),
                # a policy's metadata without one predates backends: SB3
                "backend": policy_backend(c.meta) if c.meta else None,
                "train_steps": c.meta.get("steps"),
                "train_seed": c.meta.get("seed"),
            }
            for c, spec in zip(curves, args.policy, strict=True)
        },
        **code_stamp(),
        **({"plots": [str(args.plot)]} if args.plot else {}),
    }
    if args.plot:
        response = learning_curve_response(curves, window=args.window)
        learning_curve_plot(
            response, args.plot, threshold=result["threshold"], provenance=plain_json(provenance)
        )
        print(f"plot: {args.plot}")
    if args.json_out:
        result["provenance"] = provenance
        atomic_write_text(args.json_out, json.dumps(plain_json(result), indent=2))
        print(f"results: {args.json_out}")
    return 0


def print_efficiency(result: dict) -> None:
    """Print one row per name: each measure as mean [95% interval over the seeds]."""
    print(f"{'name':16} {'seeds':>5} " + " ".join(f"{h:>26}" for _, h in _COLUMNS))
    for name, stats in result["sample_efficiency"].items():
        cells = [_cell(stats[k]) for k, _ in _COLUMNS]
        seeds = f"{stats['reached']['n']}"
        print(f"{name:16} {seeds:>5} " + " ".join(f"{c:>26}" for c in cells))
        reached = stats["reached"]
        print(f"{'':16} {'':>5} reached the threshold: {reached['mean']:.0f} of {reached['n']}")
    print(
        f"threshold {result['threshold']:.2f} (moving average of {result['window']} episodes); "
        "budget " + ", ".join(f"{n}: {s:.0f}" for n, s in result["budget_steps"].items())
    )


def _cell(s: dict) -> str:
    m, lo, hi = s["mean"], s["ci_low"], s["ci_high"]
    if not math.isfinite(m):
        return "-"
    return f"{_short(m)} [{_short(lo)}, {_short(hi)}]"


def _short(x: float) -> str:
    """Four significant digits, but whole numbers from 1000 on (no exponent for steps)."""
    return f"{x:.0f}" if abs(x) >= 1000 else f"{x:.4g}"
