"""Reading and writing gain-set files: JSON, the in-process pass memo and the verification cache.

:func:`save_gain_set` writes a :class:`~toolkit.certify.gainset.GainSet` atomically;
:func:`load_gain_set` reads one back and re-checks it (schema, plant-family hash, boxes
against the spec, the switching certificate), remembering a pass for the rest of the process
(by path, size and modification time) and across processes
(:mod:`toolkit.certify.verify_cache`, by the file's SHA-256). Both are re-exported by
:mod:`toolkit.certify.gainset`, where they are documented as the gain set's file form.

Examples
--------
>>> load_gain_set("data/gainsets/solo12.json", verify=False).robot
'solo12'
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING

from toolkit._io import atomic_write_text
from toolkit.certify.proof import families_of as _families
from toolkit.certify.proof import verify_boxes as _verify_boxes
from toolkit.certify.verify_cache import cached_verification
from toolkit.errors import ToolkitInputError

if TYPE_CHECKING:
    from toolkit.certify.gainset import GainSet

__all__ = ["load_gain_set", "save_gain_set"]


def save_gain_set(gain_set: GainSet, path: str | Path) -> Path:
    """Write ``gain_set`` as JSON, atomically (no half-written file on failure)."""
    text = json.dumps(gain_set.to_dict(), indent=2, allow_nan=False) + "\n"
    return atomic_write_text(path, text)


def load_gain_set(
    path: str | Path,
    *,
    check_plants: bool = True,
    verify: bool = True,
    samples: int = 200,
    uncertified: bool = False,
) -> GainSet:
    """Read and validate a gain-set file.

    A file that passed is remembered (by path, size and modification time) for the rest of
    the process, so the env and the commands can load it repeatedly at no cost.
    Across processes, a pass is remembered by the file's SHA-256, the toolkit version and the
    checks (:mod:`toolkit.certify.verify_cache`): an edited file never hits.

    Parameters
    ----------
    path : path-like
    check_plants : bool
        Re-linearise the robot and require the stored plant-family hash to match (and a
        switching certificate's plants to be the robot's).
    verify : bool
        Re-check the spec on the box corners, edge and face centres and ``samples`` random
        points of every group over the whole plant family (catches hand-edited bounds);
        about 2 s for Solo12. Only for certified sets: an uncertified set
        (``certified: false``) has no certificate to re-check (nor a hash, unless stored).
        A switching certificate (schema 2) is re-verified whatever ``verify`` says (ms).
    samples : int
        Random points per group when ``verify``.
    uncertified : bool
        Accept a ``certified: false`` file (its boxes are then not checked at all). Without
        it such a file is refused: the flag must not turn an edited box into a usable set.

    Raises
    ------
    ToolkitInputError
        Unreadable or malformed file, wrong schema, unknown robot, hash mismatch, a box that
        fails the spec, a switching certificate that fails, is missing where schema 2 claims
        one, or covers other boxes, or an uncertified file without ``uncertified=True``.

    Examples
    --------
    >>> load_gain_set("data/gainsets/solo12.json", verify=False).switching_certified
    False
    """
    from toolkit.certify.gainset import GainSet  # here: gainset re-exports this module

    p = Path(path)
    try:
        st = p.stat()
    except OSError:
        st = None
    if st is not None:
        key = (str(p.resolve()), st.st_size, st.st_mtime_ns, check_plants, verify, samples,
               uncertified)  # fmt: skip
        if key in _LOADED:
            return _LOADED[key]
    if st is not None and (check_plants or verify):  # passed in another process? (same bytes)
        checks = dict(check_plants=check_plants, verify=verify, samples=samples,
                      uncertified=uncertified)  # fmt: skip
        gs = cached_verification(
            p, checks, lambda: _load_gain_set(p, check_plants, verify, samples, uncertified),
            parse=lambda data: GainSet.from_dict(json.loads(data), source=str(p)),
        )  # fmt: skip
    else:
        gs = _load_gain_set(p, check_plants, verify, samples, uncertified)
    if st is not None:
        _LOADED[key] = gs
    return gs


#: Gain sets that passed :func:`load_gain_set`, by (path, size, mtime, checks).
_LOADED: dict[tuple, GainSet] = {}


def _load_gain_set(
    p: Path, check_plants: bool, verify: bool, samples: int, uncertified: bool
) -> GainSet:
    try:
        data = json.loads(p.read_text())
    except FileNotFoundError:
        raise ToolkitInputError(f"gain-set file not found: {p}") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ToolkitInputError(f"cannot read gain-set file {p}: {exc}") from None
    from toolkit.certify.gainset import GainSet

    gs = GainSet.from_dict(data, source=str(p))
    if not gs.certified:
        if not uncertified:
            raise ToolkitInputError(
                f'{p} is marked "certified": false (its boxes are not checked); pass '
                "--uncertified (uncertified=True) to use it anyway"
            )
        if gs.switching_certified:
            raise ToolkitInputError(f"{p}: an uncertified set cannot carry a switching proof")
    # An uncertified (provisional) set has no certificate to re-check, and may carry no hash.
    check_plants = check_plants and (gs.certified or bool(gs.plant_hash))
    verify = verify and gs.certified
    families = _families(gs.robot) if check_plants or verify else None
    if families is not None:
        # The hash rounds: a build of Pinocchio may move a parameter across a rounding
        # boundary. A switching-certified set records each plant, so check_switching below
        # compares them to PLANT_RTOL instead (and refuses any plant that moved further).
        recorded = gs.switching_certified and set(gs.groups) == set(families)
        if check_plants and families.hash() != gs.plant_hash and not recorded:
            raise ToolkitInputError(
                f"{p}: plant-family hash {gs.plant_hash[:12]}... does not match robot "
                f"{gs.robot!r} ({families.hash()[:12]}...); re-run sacpid certify"
            )
        if verify:
            _verify_boxes(gs, families, samples, str(p))
    if gs.switching_certified:
        from toolkit.certify.proof import check_switching

        check_switching(gs, str(p), families if check_plants else None)
    return gs
