"""The simulated rig: the compiled models of :mod:`airsled.rig.kernels` behind the Rig interface."""

from __future__ import annotations

from collections.abc import Mapping
from typing import TypedDict

import numpy as np

from airsled.params import FloatArray, RigProfile
from airsled.rig import kernels


class SimulatedRigState(TypedDict):
    """A checkpoint of a :class:`SimulatedRig`: its state vector and its generator's state."""

    state: FloatArray
    rng: Mapping[str, object]


class SimulatedRig:
    """An air sled simulated with the ``ideal`` or ``realistic`` model of ``profile``.

    ``rng`` drives the thrust, wire and sensor noise; the rig advances it in place. A new rig
    rests at ``x = start_x``.
    """

    def __init__(
        self,
        profile: RigProfile | None = None,
        rng: np.random.Generator | None = None,
        start_x: float = 0.0,
    ) -> None:
        self.profile = profile or RigProfile()
        self.kernel_params = self.profile.kernel_params()
        self.rng = rng if rng is not None else np.random.default_rng()
        self.state = kernels.new_state()
        self.place(start_x, 0.0)

    def observe(self) -> tuple[float, float]:
        return float(self.state[kernels.X_MEAS]), float(self.state[kernels.V_MEAS])

    def true_state(self) -> tuple[float, float]:
        """The model's exact (x, v), which a physical rig cannot know."""
        return float(self.state[kernels.X]), float(self.state[kernels.V])

    def step(self, action: int) -> tuple[float, float]:
        if not 0 <= action < self.profile.n_actions:
            raise ValueError(f"action must be in 0..{self.profile.n_actions - 1}, got {action}")
        x, v = kernels.step(self.state, self.kernel_params, int(action), self.rng)
        return float(x), float(v)

    def place(self, x: float, v: float = 0.0) -> None:
        if not 0.0 <= x <= self.profile.track_length:
            raise ValueError(f"x must be on the track [0, {self.profile.track_length}], got {x}")
        kernels.place(self.state, self.kernel_params, float(x), float(v))

    def safe(self) -> None:
        """Nothing to make safe in simulation; the next step's action decides the motor."""

    def close(self) -> None:
        """Nothing to release."""

    # checkpointing -------------------------------------------------------------------
    def get_state(self) -> SimulatedRigState:
        return {"state": self.state.copy(), "rng": self.rng.bit_generator.state}

    def set_state(self, saved: SimulatedRigState) -> None:
        self.state[:] = saved["state"]
        self.rng.bit_generator.state = saved["rng"]
