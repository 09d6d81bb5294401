"""airsled: autonomous pseudo-episodic actor-critic learning on an inclined air track.

A reference implementation of Haughn et al., "Autonomous Learning in a Pseudo-Episodic
Physical Environment", J Intell Robot Syst 104:32 (2022).

Importing ``airsled`` is light, so that the command line starts in a fraction of a second: the
names below are imported on first use (``airsled.AirSledEnv`` imports Gymnasium and the compiled
kernels). ``gym.make("airsled:airsled/AirSled-v0")`` imports this package, which registers
``airsled/AirSled-v0`` (Gymnasium's convention; :mod:`airsled._gym`); so do ``import
airsled.env`` and :func:`register_envs`.
"""

import sys
from typing import Any

from airsled._gym import register_envs

__all__ = [
    "AgentParams",
    "AirSledEnv",
    "RigProfile",
    "SchemeParams",
    "__version__",
    "register_envs",
]

# gym.make("airsled:...") imports this package with Gymnasium loaded: register then, without
# ever importing Gymnasium here (gymnasium >= 1.0 reads no "gymnasium.envs" entry point)
if "gymnasium" in sys.modules:
    register_envs()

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
