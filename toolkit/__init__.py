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

from toolkit.envs import ENV_ID, EnvConfig, Solo12GainTuningEnv, load_env_config
from toolkit.errors import ToolkitInputError
from toolkit.gait import TrotConfig, TrotGait
from toolkit.loops import PIDPlantLoops, family_margins, pid_loops
from toolkit.margins import LoopBatch, Margins, TransferFunctionLoops, closed_loop_poles, margins
from toolkit.mimo import MimoModel, decentralized_closed_loop, mimo_linearization
from toolkit.pid import DiscretePID, PIDConfig, PIDGains, pid_transfer_function
from toolkit.plants import JointPlant, LinearizationConfig, PlantFamilies, PlantFamily, linearize
from toolkit.robots import ActuatorParams, Robot, available_robots, load_robot

__all__ = [
    "ENV_ID",
    "ActuatorParams",
    "DiscretePID",
    "EnvConfig",
    "JointPlant",
    "LinearizationConfig",
    "LoopBatch",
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
    "closed_loop_poles",
    "decentralized_closed_loop",
    "family_margins",
    "linearize",
    "load_env_config",
    "load_robot",
    "margins",
    "mimo_linearization",
    "pid_loops",
    "pid_transfer_function",
]
