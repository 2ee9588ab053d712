"""Scoring stored stance measurements against a stance model, without simulating.

:func:`stance_rescore` takes the rows of a document written by ``sacpid validate --stance``
(:func:`toolkit.sim.stance_validation.stance_validate`) and recomputes the predictions with
another stance model (:data:`toolkit.stance_model.STANCE_MODELS`): PyBullet's onsets do not
depend on the model they are compared with (the bisection always starts from the dead-load
guess), so a new model can be scored against a stored run.
"""

from __future__ import annotations

import math
from typing import Any

from toolkit.errors import ToolkitInputError
from toolkit.robots import Robot
from toolkit.sim.stance_validation import (
    ONSETS,
    StanceConfig,
    _chosen_predictions,
    _scored,
    stance_predictions,
)

__all__ = ["stance_rescore"]


def stance_rescore(
    robot: Robot, stored: dict[str, Any], config: StanceConfig | None = None
) -> dict[str, Any]:
    """The rows of a stored :func:`stance_validate` document, scored against ``config``'s model.

    The measurements are the stored ones (nothing is simulated); ``predicted`` and the errors
    are recomputed with ``config.stance_model`` at the stored rows' nominal gains
    (``config.nominal``), and the dead-load prediction is kept as ``predicted_dead_load``.

    Examples
    --------
    >>> from toolkit.robots import load_robot
    >>> row = {"group": "HAA", "payload": 0.0, "onset": "kp_low", "substeps": 1,
    ...        "predicted": 1.1856, "measured": 0.4054}
    >>> out = stance_rescore(load_robot("solo12"), {"rows": [row]},
    ...                      StanceConfig(stance_model="contact_mimo"))
    >>> round(out["rows"][0]["rel_error"], 3), out["rows"][0]["within_target"]
    (0.042, True)
    """
    cfg = config or StanceConfig()
    rows = stored.get("rows") if isinstance(stored, dict) else None
    if not isinstance(rows, list) or not rows:
        raise ToolkitInputError("the stored stance validation has no rows")
    cache: dict[tuple[str, float, int], tuple[dict[str, float], dict[str, float]]] = {}
    out = []
    for r in rows:
        try:
            key = (str(r["group"]), float(r["payload"]), int(r.get("substeps", 1)))
            measured = r["measured"]
            onset = str(r["onset"])
        except (KeyError, TypeError, ValueError):
            raise ToolkitInputError(f"a stored stance row lacks group/payload/onset: {r}") from None
        if onset not in ONSETS or key[0] not in robot.groups:
            raise ToolkitInputError(f"stored row with unknown onset or group: {r}")
        if key not in cache:
            dead = stance_predictions(robot, key[0], key[1], cfg.nominal)
            cache[key] = (_chosen_predictions(robot, key[0], key[1], cfg, dead, key[2]), dead)
        chosen, dead = cache[key]
        # JSON keeps no infinities: a stored null is "no onset found" (0 for kp_low).
        m = math.nan if measured is None else float(measured)
        row = {**r, "measured": m, "predicted": dead[onset]}
        out.append(_scored(row, chosen, dead, cfg))
    return {"rows": out, "all_within_target": all(r["within_target"] for r in out)}
