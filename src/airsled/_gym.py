"""Registering ``airsled/AirSled-v0`` with Gymnasium, by Gymnasium's own convention.

``gym.make("airsled:airsled/AirSled-v0")`` imports the module named before the colon, the
``airsled`` package, and the package registers its environment as it is imported. Importing
:mod:`airsled.env`, or calling :func:`register_envs`, registers it too::

    import gymnasium as gym
    env = gym.make("airsled:airsled/AirSled-v0")   # imports airsled, which registers the env

    import airsled.env                             # or: airsled.register_envs()
    env = gym.make("airsled/AirSled-v0")

Importing Gymnasium (and numpy) costs a few tenths of a second, which the command line must not
pay for ``--help``: so ``import airsled`` registers only when Gymnasium is already imported (as it
is when Gymnasium itself imports airsled), and never imports it.
"""

from __future__ import annotations

__all__ = ["ENV_ID", "MAX_EPISODE_STEPS", "register_envs"]

ENV_ID = "airsled/AirSled-v0"
# A training episode of the paper is 400 steps (20 s at 20 Hz, paper §3.1).
MAX_EPISODE_STEPS = 400


def register_envs() -> None:
    """Register ``airsled/AirSled-v0`` with Gymnasium; calling it again does nothing."""
    import gymnasium

    if ENV_ID in gymnasium.registry:
        return
    gymnasium.register(
        id=ENV_ID,
        entry_point="airsled.env:AirSledEnv",
        max_episode_steps=MAX_EPISODE_STEPS,
    )
