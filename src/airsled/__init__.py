"""airsled: autonomous pseudo-episodic actor-critic learning on an inclined air track.

A reference implementation of Haughn et al., "Autonomous Learning in a Pseudo-Episodic
Physical Environment", J Intell Robot Syst 104:32 (2022).

Importing ``airsled`` is light, so that the command line starts in a fraction of a second: the
names below are imported on first use (``airsled.AirSledEnv`` imports Gymnasium and the compiled
kernels), and ``airsled/AirSled-v0`` is registered with Gymnasium as soon as Gymnasium is
imported, before or after ``import airsled`` (see :mod:`airsled._gym`).
"""

from typing import Any

from airsled._gym import register_envs, register_when_gymnasium_loads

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

_WHERE = {
    "AgentParams": "airsled.params",
    "RigProfile": "airsled.params",
    "SchemeParams": "airsled.params",
    "AirSledEnv": "airsled.env",
}


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("airsled")
    except PackageNotFoundError:  # running from a source tree without installation
        return "0.0.0+unknown"


def __getattr__(name: str) -> Any:
    if name == "__version__":  # importlib.metadata costs tens of milliseconds
        value = globals()["__version__"] = _version()
        return value
    if name in _WHERE:
        import importlib

        value = getattr(importlib.import_module(_WHERE[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'airsled' has no attribute {name!r}")
