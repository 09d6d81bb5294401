"""The arrays one learner owns: weights, traces, replay buffer and per-step scratch."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from airsled.agents.replay import new_buffer
from airsled.features import n_features

# The arrays that define a learner (saved in checkpoints); the rest is scratch.
PERSISTENT = ("theta", "w", "z_theta", "z_w", "transitions", "actions", "meta")


@dataclass
class AgentState:
    theta: np.ndarray  # actor weights (n_actions, n_features)
    w: np.ndarray  # critic weights (n_features,)
    z_theta: np.ndarray  # actor eligibility trace
    z_w: np.ndarray  # critic eligibility trace
    transitions: np.ndarray  # replay buffer (capacity, 5): x, v, x', v', R
    actions: np.ndarray  # replay buffer actions
    meta: np.ndarray  # replay buffer [count, position]
    phi: np.ndarray  # scratch: phi(S)
    phi_next: np.ndarray  # scratch: phi(S')
    probs: np.ndarray  # scratch: pi(.|S)
    probs_scratch: np.ndarray  # scratch: pi during PPO passes / replay
    grad: np.ndarray  # scratch: phi with per-feature step sizes (step_scaling = fourier)

    @classmethod
    def zeros(
        cls, n_actions: int, order: int, replay_capacity: int, init: float = 0.0
    ) -> AgentState:
        f = n_features(order)
        transitions, actions, meta = new_buffer(replay_capacity)
        return cls(
            theta=np.full((n_actions, f), init),
            w=np.full(f, init),
            z_theta=np.zeros((n_actions, f)),
            z_w=np.zeros(f),
            transitions=transitions,
            actions=actions,
            meta=meta,
            phi=np.zeros(f),
            phi_next=np.zeros(f),
            probs=np.zeros(n_actions),
            probs_scratch=np.zeros(n_actions),
            grad=np.zeros(f),
        )

    def arrays(self) -> dict[str, np.ndarray]:
        return {name: getattr(self, name).copy() for name in PERSISTENT}

    def load_arrays(self, arrays: dict[str, np.ndarray]) -> None:
        for name in PERSISTENT:
            target = getattr(self, name)
            if arrays[name].shape != target.shape:
                raise ValueError(
                    f"checkpoint array {name} has shape {arrays[name].shape}, "
                    f"expected {target.shape}"
                )
            target[...] = arrays[name]
