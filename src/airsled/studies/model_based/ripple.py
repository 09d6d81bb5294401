"""A force no rig profile can represent: the track's ripple, and the paper's control test on a
rig that has it (docs/model_based.md, "A force no profile can represent").

The identified model of a *plan* or *Dyna* run (docs/model_based.md, docs/identify.md) is a
:class:`~airsled.params.RigProfile`: a thrust curve, one constant down-track gravity (eq.
10-11), on the realistic model also the latency, the wires' end zones, the ends and the noise.
A force that varies along the track other than at its ends has no field there. The ripple is
such a force: an air track laid on supports a distance λ apart sags between them, so its slope,
and with it the down-track pull, varies periodically along the track,

    a_ripple(x) = A sin(2π x / λ)      (m/s^2, added to eq. 10's acceleration),

evaluated at the step's start position, as the wires' push is (docs/algorithms.md). It is not
part of :class:`~airsled.params.RigProfile` (whose fields every checkpoint, config digest and
profile file carries): :class:`RippleRig` adds it around the simulator's own step
(:func:`airsled.rig.kernels.step`) by lowering that step's gravity by ``a_ripple(x)``, so
everything else (thrust noise, wires, latency, sensor chain, the ends) is the simulator's, bit
for bit. With ``amplitude = 0`` (:data:`OFF`) the rig is the simulator itself.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from airsled.params import RigProfile
from airsled.rig import kernels
from airsled.rig.simulated import SimulatedRig, SimulatedRigState

__all__ = ["OFF", "STUDY_RIPPLE", "RippleRig", "TrackRipple", "control_test_on"]


def _p(default: float, unit: str, source: str, doc: str) -> Any:
    return field(default=default, metadata={"unit": unit, "source": source, "doc": doc})


@dataclass(frozen=True)
class TrackRipple:
    """The track's ripple a(x) = amplitude · sin(2π x / wavelength) (module docstring)."""

    amplitude: float = _p(
        0.0,
        "m/s^2",
        "off by default: the paper's rig and the project's models have none",
        "A, the largest down-track acceleration of the ripple (positive: up-track at x = λ/4)",
    )
    wavelength: float = _p(
        0.25,
        "m",
        "assumed: an air track on supports every 25 cm (not in the paper)",
        "λ, the distance between the supports: the ripple's period along the track",
    )

    def __post_init__(self) -> None:
        if not (math.isfinite(self.amplitude) and 0.0 <= self.amplitude <= 10.0):
            raise ValueError(f"ripple amplitude must be in [0, 10] m/s^2, got {self.amplitude}")
        if not (math.isfinite(self.wavelength) and 0.0 < self.wavelength <= 100.0):
            raise ValueError(f"ripple wavelength must be in (0, 100] m, got {self.wavelength}")

    @property
    def on(self) -> bool:
        return self.amplitude > 0.0

    def accel(self, x: float) -> float:
        """a_ripple(x) in m/s^2."""
        return self.amplitude * math.sin(2.0 * math.pi * x / self.wavelength)

    def describe(self) -> str:
        return (
            f"a(x) = {self.amplitude:g} m/s^2 · sin(2π x / {self.wavelength:g} m)"
            if self.on
            else "none"
        )


#: no ripple: the simulator as it is
OFF = TrackRipple()
#: the study's case: 0.1 m/s^2 (about 20 % of the incline's G = 0.52 m/s^2, a slope that
#: varies by ±0.6° on the 10° incline; assumed) with supports every 25 cm
STUDY_RIPPLE = TrackRipple(amplitude=0.1, wavelength=0.25)


class RippleRig:
    """A simulated rig of ``profile`` with the track's ``ripple`` (the
    :class:`~airsled.rig.base.Rig` interface; ``true_state``, ``get_state`` and ``set_state`` as
    :class:`SimulatedRig`).

    Every step is :func:`airsled.rig.kernels.step` with that step's gravity lowered by
    ``ripple.accel(x)`` at the true position where it starts: the ripple enters eq. 10 exactly
    where the incline does. The scheme drives it step by step (it is not a
    :class:`SimulatedRig`, so :class:`airsled.scheme.Run` takes its Python loop).
    """

    def __init__(
        self,
        profile: RigProfile,
        ripple: TrackRipple,
        rng: np.random.Generator | None = None,
        start_x: float = 0.0,
    ) -> None:
        self.sim = SimulatedRig(profile, rng, start_x=start_x)
        self.profile = self.sim.profile
        self.ripple = ripple
        self.kernel_params = self.sim.kernel_params

    def observe(self) -> tuple[float, float]:
        return self.sim.observe()

    def true_state(self) -> tuple[float, float]:
        return self.sim.true_state()

    def step(self, action: int) -> tuple[float, float]:
        if not 0 <= action < self.profile.n_actions:
            raise ValueError(f"action must be in 0..{self.profile.n_actions - 1}, got {action}")
        p = self.kernel_params
        if self.ripple.on:
            x = float(self.sim.state[kernels.X])
            p = p._replace(gravity=p.gravity - self.ripple.accel(x))
        x2, v2 = kernels.step(self.sim.state, p, int(action), self.sim.rng)
        return float(x2), float(v2)

    def place(self, x: float, v: float = 0.0) -> None:
        self.sim.place(x, v)

    def safe(self) -> None:
        """Nothing to make safe in simulation."""

    def close(self) -> None:
        """Nothing to release."""

    def get_state(self) -> SimulatedRigState:
        return self.sim.get_state()

    def set_state(self, saved: SimulatedRigState) -> None:
        self.sim.set_state(saved)


def control_test_on(
    policy: Any, profile: RigProfile, ripple: TrackRipple, steps: int | None = None
) -> float:
    """The paper's control test (§5, Fig. 6) of ``policy`` on a :class:`RippleRig`: from rest at
    each of :data:`~airsled.experiments.control.CONTROL_STARTS`, ``steps`` steps (400) on the
    noise stream :data:`~airsled.experiments.control.CONTROL_SEED`, the summed reward of the
    measured position; returns the two starts' sum (``"combined"``). ``policy``: a learner
    (its greedy action) or a :class:`~airsled.control.Controller` (a fresh copy, reset on the
    first measurement with the rig's pending action 0, as
    :func:`airsled.control.controller.control_run` does)."""
    from airsled.experiments.control import CONTROL_SEED, CONTROL_STARTS, CONTROL_STEPS

    n = CONTROL_STEPS if steps is None else steps
    combined = 0.0
    for x0 in CONTROL_STARTS:
        rig = RippleRig(profile, ripple, np.random.default_rng(CONTROL_SEED), start_x=x0)
        obs = rig.observe()
        controller = None
        if hasattr(policy, "fresh"):
            controller = policy.fresh()
            controller.reset(obs, pending=0)
        total = 0.0
        for _ in range(n):
            # a controller acts on the measurement; a learner greedily on its features
            a = controller.act(obs) if controller is not None else int(policy.greedy(np.array(obs)))
            obs = rig.step(a)
            total += float(kernels.reward(rig.kernel_params, obs[0]))
        combined += total
    return combined
