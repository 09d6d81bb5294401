"""The air-sled rig: its interface, the simulated models and their compiled physics."""

from airsled.rig.base import Rig, RigError
from airsled.rig.simulated import SimulatedRig

__all__ = ["Rig", "RigError", "SimulatedRig"]
