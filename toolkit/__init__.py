"""sac-pid-toolkit: classical control analysis of legged-robot joint PID gains.

The flow reads top to bottom, each stage taking the previous stage's artefact:

>>> import numpy as np
>>> import toolkit as tk
>>> robot = tk.load_robot("solo12")                       # stage 1: robot model
>>> families = tk.linearize(robot)                        # stage 2: joint plant families
>>> m = tk.family_margins(np.array([[3.0, 0.0, 0.3]]), families["KFE"])   # stage 3
>>> bool(m.worst(axis=-1).stable[0])
True

The RL stack (:mod:`toolkit.envs`, :mod:`toolkit.rl`) loads only when first used.
"""

# The stage-4 package itself, callable as its main function (``tk.certify(robot)``), so that the
# name is not shadowed by the function and ``import toolkit.certify.gainset`` keeps working.
import toolkit.certify as certify
from toolkit import _compat
from toolkit._provenance import __version__
from toolkit.certify import (
    GainSet,
    MarginSpec,
    certify_gain_box,
    design_fixed_gains,
    load_gain_set,
    load_margin_spec,
    save_gain_set,
)
from toolkit.errors import ToolkitInputError
from toolkit.gait import TrotConfig, TrotGait
from toolkit.loops import PIDPlantLoops, family_margins, pid_loops
from toolkit.margins import LoopBatch, Margins, TransferFunctionLoops, closed_loop_poles, margins
from toolkit.mimo import MimoModel, decentralized_closed_loop, mimo_linearization
from toolkit.pid import DiscretePID, PIDConfig, PIDGains, pid_transfer_function
from toolkit.plants import JointPlant, LinearizationConfig, PlantFamilies, PlantFamily, linearize
from toolkit.robots import ActuatorParams, Robot, available_robots, load_robot

_compat.install()

#: Names of the RL stack, imported from :mod:`toolkit.envs` on first use only, so that the
#: analysis core never loads gymnasium, pybullet or torch.
_LAZY_ENV_NAMES = ("ENV_ID", "EnvConfig", "Solo12GainTuningEnv", "load_env_config")


def __getattr__(name: str) -> object:
    if name in _LAZY_ENV_NAMES:
        import toolkit.envs

        return getattr(toolkit.envs, name)
    raise AttributeError(f"module 'toolkit' has no attribute {name!r}")


__all__ = [
    "ENV_ID",
    "ActuatorParams",
    "DiscretePID",
    "EnvConfig",
    "GainSet",
    "JointPlant",
    "LinearizationConfig",
    "LoopBatch",
    "MarginSpec",
    "Margins",
    "MimoModel",
    "PIDConfig",
    "PIDGains",
    "PIDPlantLoops",
    "PlantFamilies",
    "PlantFamily",
    "Robot",
    "Solo12GainTuningEnv",
    "ToolkitInputError",
    "TransferFunctionLoops",
    "TrotConfig",
    "TrotGait",
    "__version__",
    "available_robots",
    "certify",
    "certify_gain_box",
    "closed_loop_poles",
    "decentralized_closed_loop",
    "design_fixed_gains",
    "family_margins",
    "linearize",
    "load_env_config",
    "load_gain_set",
    "load_margin_spec",
    "load_robot",
    "margins",
    "mimo_linearization",
    "pid_loops",
    "pid_transfer_function",
    "save_gain_set",
]
