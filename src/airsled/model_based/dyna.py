"""*Dyna*: the learner also trains on transitions the identified rig model generates
(Sutton 1990, Dyna; Sutton & Barto 2018 §8.2; docs/model_based.md).

Each exploration episode identifies the rig model from the run's own transitions (:mod:`.episodes`,
in a thread beside the episode). When the episode ends, the learner runs :data:`DYNA_STEPS`
steps of its own policy on a simulated rig of that model, placed at the real rig's last
measured state, and makes its ordinary training update at each (``act`` and ``learn``: A2C
eq. 1-4, A2C(λ) eq. 5-8, PPO eq. 5-9, traces cleared first), the reward that of the measured
position as on the rig. The model rig's noise is its own stream (seeded by the run's seed and the
episode), so a resumed run makes the same updates. Exploration steps themselves teach the
learner nothing (their steps are data for the model), and training episodes follow the learner
as in the base variant. Before the first model there are no simulated updates.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from airsled.model_based.episodes import ModelBasedEpisodes

__all__ = ["DYNA_STEPS", "DYNA_STREAM", "DynaEpisodes", "make_episodes"]

#: steps, project choice: as many updates per exploration episode as ER's replay makes on the
#: paper's scheme (10 draws × 200 steps, paper §3.2), 100 s of simulated rig time
DYNA_STEPS = 2000
#: the first word of the model rig's seed (its stream is apart from the run's two)
DYNA_STREAM = 0xD7A


class DynaEpisodes(ModelBasedEpisodes):
    """*Dyna*'s Python side: the model and the simulated training steps on it."""

    name = "dyna"

    def use(self, run: Any, episode: int, entry: dict[str, Any]) -> None:
        from airsled.rig import SimulatedRig
        from airsled.rig import kernels as rk

        profile = self.profile
        if profile is None:
            entry["dyna_steps"] = 0
            return
        t0 = time.perf_counter()
        rig = SimulatedRig(profile, np.random.default_rng([DYNA_STREAM, self.seed, episode]))
        x, v, _ = self.last_measured()
        rig.place(
            float(np.clip(x, 0.0, profile.track_length)),
            float(np.clip(v, -profile.v_max, profile.v_max)),
        )
        learner = run.learner
        learner.start_episode("train")
        obs = np.array(rig.observe(), dtype=np.float64)
        for _ in range(DYNA_STEPS):
            a, weight = learner.act(obs)
            x2, v2 = rig.step(a)
            obs_next = np.array((x2, v2))
            learner.learn(obs, a, weight, float(rk.reward(rig.kernel_params, x2)), obs_next, False)
            obs = obs_next
        entry["dyna_steps"] = DYNA_STEPS
        entry["dyna_seconds"] = round(time.perf_counter() - t0, 4)


def make_episodes(run: Any) -> DynaEpisodes:
    return DynaEpisodes(run)
