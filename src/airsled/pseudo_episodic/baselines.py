"""What the pseudo-episodic scheme is measured against: episodic training with oracle resets.

Naive reset-free training needs no class of its own: it is
``PseudoEpisodic(env, train_steps, explore_steps=0)``, one continuing episode cut into
training episodes by truncation only.
"""

from __future__ import annotations

from typing import Any

import gymnasium

from airsled.pseudo_episodic.wrapper import PseudoEpisodic

__all__ = ["OracleResets"]


class OracleResets(PseudoEpisodic):
    """Episodic training with a real reset before every training episode: what only a
    simulator (or a person at every episode) allows.

    The same schedule, test cadence and counts as :class:`PseudoEpisodic`, without exploration
    episodes: every ``reset()`` after the first resets the env from its standard start
    distribution, and each such reset is an intervention (``info["intervention"]`` is
    ``"requested"``).
    """

    def __init__(self, env: gymnasium.Env, train_steps: int, test_every: int = 2) -> None:
        super().__init__(env, train_steps, 0, test_every=test_every)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        if self._started:
            options = {**(options or {}), "intervention": True}
        return super().reset(seed=seed, options=options)
