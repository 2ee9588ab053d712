"""Stage 4: the margin spec, margin-optimal gains, certified gain boxes and their files.

Modules, in flow order:

- :mod:`~toolkit.certify.spec`: the frozen :class:`MarginSpec` and its check;
- :mod:`~toolkit.certify.checker`: :class:`FamilyChecker`, the spec check of many candidates;
- :mod:`~toolkit.certify.casadi_loop`: the loop ``C P`` as CasADi expressions;
- :mod:`~toolkit.certify.box`: :func:`certify_gain_box`, the largest verified gain box;
- :mod:`~toolkit.certify.design`: :func:`design_fixed_gains` and :func:`certify`, which runs
  both for every joint group of a robot (CasADi + IPOPT);
- :mod:`~toolkit.certify.schedule`: stance/swing boxes (:func:`schedule_gain_set`);
- :mod:`~toolkit.certify.switching`: the switched closed loops and the dwell certificate;
- :mod:`~toolkit.certify.lmi` (with :mod:`~toolkit.certify.sdp`): the switched-system LMI
  certificate of a group's phase boxes, through cvxpy (not imported here: cvxpy loads on use);
- :mod:`~toolkit.certify.falsify`: adversarial switching sequences beside the proof;
- :mod:`~toolkit.certify.contact_certificate`: a set's stance boxes re-checked on the
  whole-body contact stance model (not imported here: its name is its main function's);
- :mod:`~toolkit.certify.gainset`: the :class:`GainSet` artefact and its JSON I/O (imports the
  checker, never the design).

The package is also callable as the stage's main function: ``toolkit.certify(robot, spec)`` is
:func:`~toolkit.certify.design.certify` (so ``from toolkit import certify`` keeps meaning the
function it always did), and ``import toolkit.certify.gainset`` still finds the submodule.

Examples
--------
>>> from toolkit.certify import MarginSpec
>>> MarginSpec().min_phase_margin_deg
45.0
>>> import toolkit
>>> import toolkit.certify.gainset as gainset_module
>>> callable(toolkit.certify), gainset_module.__name__
(True, 'toolkit.certify.gainset')
"""

import sys
import types
from typing import Any

from toolkit.certify.checker import FamilyChecker, box_points
from toolkit.certify.design import certify, certify_gain_box, design_fixed_gains
from toolkit.certify.gainset import GainSet, load_gain_set, save_gain_set
from toolkit.certify.schedule import schedule_gain_set
from toolkit.certify.spec import MarginSpec, SpecCheck, load_margin_spec, spec_violations

__all__ = [
    "FamilyChecker",
    "GainSet",
    "MarginSpec",
    "SpecCheck",
    "box_points",
    "certify",
    "certify_gain_box",
    "design_fixed_gains",
    "load_gain_set",
    "load_margin_spec",
    "save_gain_set",
    "schedule_gain_set",
    "spec_violations",
]


class _StagePackage(types.ModuleType):
    """``toolkit.certify``: the stage-4 package, callable as :func:`certify`."""

    def __call__(self, *args: Any, **kwargs: Any) -> GainSet:
        return certify(*args, **kwargs)


sys.modules[__name__].__class__ = _StagePackage
