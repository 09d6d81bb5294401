"""airsled: autonomous pseudo-episodic actor-critic learning on an inclined air track.

A reference implementation of Haughn et al., "Autonomous Learning in a Pseudo-Episodic
Physical Environment", J Intell Robot Syst 104:32 (2022).

Importing ``airsled`` is light (the command line starts in a fraction of a second): the
Gymnasium environment is imported on first use (``airsled.AirSledEnv``), and
``airsled/AirSled-v0`` is registered with Gymnasium as soon as Gymnasium is imported, before or
after ``import airsled`` (see :mod:`airsled._gym`).
"""

from importlib.metadata import PackageNotFoundError, version
from typing import Any

try:
    __version__ = version("airsled")
except PackageNotFoundError:  # running from a source tree without installation
    __version__ = "0.0.0+unknown"

from airsled._gym import register_envs, register_when_gymnasium_loads  # noqa: E402
from airsled.params import AgentParams, RigProfile, SchemeParams  # noqa: E402

__all__ = [
    "AgentParams",
    "AirSledEnv",
    "RigProfile",
    "SchemeParams",
    "__version__",
    "register_envs",
]

# gymnasium >= 1.0 no longer reads the "gymnasium.envs" entry point
register_when_gymnasium_loads()


def __getattr__(name: str) -> Any:
    if name == "AirSledEnv":  # imports gymnasium, numpy and the compiled kernels
        from airsled.env import AirSledEnv

        return AirSledEnv
    raise AttributeError(f"module 'airsled' has no attribute {name!r}")
