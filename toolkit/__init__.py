"""sac-pid-toolkit: classical control analysis of legged-robot joint PID gains.

The flow reads top to bottom, each stage taking the previous stage's artefact:

>>> import numpy as np
>>> import toolkit as tk
>>> robot = tk.load_robot("solo12")                       # stage 1: robot model
>>> families = tk.linearize(robot)                        # stage 2: joint plant families
>>> m = tk.family_margins(np.array([[3.0, 0.0, 0.3]]), families["KFE"])   # stage 3
>>> bool(m.worst(axis=-1).stable[0])
True
"""

__version__ = "0.1.0"

from toolkit.certify import certify, certify_gain_box, design_fixed_gains
from toolkit.envs import ENV_ID, EnvConfig, Solo12GainTuningEnv, load_env_config
from toolkit.errors import ToolkitInputError
from toolkit.gainset import GainSet, load_gain_set, save_gain_set
from toolkit.gait import TrotConfig, TrotGait
from toolkit.loops import PIDPlantLoops, family_margins, pid_loops
from toolkit.margins import LoopBatch, Margins, TransferFunctionLoops, closed_loop_poles, margins
from toolkit.mimo import MimoModel, decentralized_closed_loop, mimo_linearization
from toolkit.pid import DiscretePID, PIDConfig, PIDGains, pid_transfer_function
from toolkit.plants import JointPlant, LinearizationConfig, PlantFamilies, PlantFamily, linearize
from toolkit.robots import ActuatorParams, Robot, available_robots, load_robot
from toolkit.spec import MarginSpec, load_margin_spec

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
