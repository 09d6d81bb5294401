"""airsled: autonomous pseudo-episodic actor-critic learning on an inclined air track.

A reference implementation of Haughn et al., "Autonomous Learning in a Pseudo-Episodic
Physical Environment", J Intell Robot Syst 104:32 (2022).
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("airsled")
except PackageNotFoundError:  # running from a source tree without installation
    __version__ = "0.0.0+unknown"

from airsled.params import AgentParams, RigProfile, SchemeParams  # noqa: E402

__all__ = ["AgentParams", "RigProfile", "SchemeParams", "__version__"]

from airsled.env import AirSledEnv, register_envs  # noqa: E402

register_envs()  # gymnasium >= 1.0 no longer reads the "gymnasium.envs" entry point
__all__ += ["AirSledEnv", "register_envs"]
