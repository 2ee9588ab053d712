"""PyBullet simulation layer: world, terrain, energy meter, feedforward and the trot runner.

Examples
--------
>>> from toolkit.sim import parse_terrain
>>> parse_terrain("rough:1").amplitude
0.005
"""

from toolkit.sim.energy import EnergyMeter, EnergySnapshot, EnergySummary, cost_of_transport
from toolkit.sim.feedforward import FEEDFORWARDS, GaitTorqueTable, id_floor_power, stance_torques
from toolkit.sim.runner import SimResult, StepRecord, TrotSimulation, simulate
from toolkit.sim.steplog import StepLog
from toolkit.sim.terrain import Terrain, TerrainConfig, height_grid, make_terrain, parse_terrain
from toolkit.sim.world import SimWorld

__all__ = [
    "FEEDFORWARDS",
    "EnergyMeter",
    "EnergySnapshot",
    "EnergySummary",
    "GaitTorqueTable",
    "SimResult",
    "SimWorld",
    "StepLog",
    "StepRecord",
    "Terrain",
    "TerrainConfig",
    "TrotSimulation",
    "cost_of_transport",
    "height_grid",
    "id_floor_power",
    "make_terrain",
    "parse_terrain",
    "simulate",
    "stance_torques",
]
