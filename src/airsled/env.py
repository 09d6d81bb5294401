"""The Gymnasium face of the simulated rig: ``airsled/AirSled-v0``.

The physics lives in :mod:`airsled.rig.kernels` behind :class:`~airsled.rig.simulated.SimulatedRig`;
this module only turns the rig's measurements into observations and the agent's discrete actions
into motor values, in the shape Gymnasium's classic-control environments have.
"""

from __future__ import annotations

from typing import Any, SupportsFloat

import gymnasium
import numpy as np
from gymnasium import spaces

from airsled._gym import ENV_ID, MAX_EPISODE_STEPS, register_envs
from airsled.params import MODELS, RigProfile
from airsled.rig import kernels
from airsled.rig.simulated import SimulatedRig

__all__ = ["ENV_ID", "MAX_EPISODE_STEPS", "STARTS", "AirSledEnv", "register_envs"]

STARTS = ("rest", "uniform")


class AirSledEnv(gymnasium.Env[np.ndarray, np.int64]):
    """
    ## Description

    A sled floats on an air track inclined 10°, pushed up-track by one propeller (Haughn et al.,
    "Autonomous Learning in a Pseudo-Episodic Physical Environment", J Intell Robot Syst 104:32,
    2022, §3.3). Gravity pulls it down-track with G = 0.52 m/s²; the propeller's thrust T(m)
    depends on the motor value m. The goal is to hold the sled at the target x* = 0.6 m, the
    middle of the 1.2 m track. Each step lasts Δt = 0.05 s (20 Hz) and follows eq. 10–11:

        x' = x + (T − G)/2 · Δt² + v·Δt,    v' = v + (T − G)·Δt

    with T(m) = a_max (1 − e^(−m/τ)), a_max = 0.85 m/s², τ = 100/ln 10 (the project's curve
    for the paper's Fig. 2, docs/algorithms.md), so that m = 100 gives 90 % of a_max and hover is
    near m ≈ 40. The ends are padded (paper §4.1); how the paper's simulation treated them is not
    stated, and by default they return the sled: ``profile.track_ends = "bounce"`` reverses the
    velocity into an end scaled by the restitution (``restitution`` = 1.0 on the ideal model,
    ``rig_restitution`` = 0.5 on the realistic one) and limits the speed to 1 m/s (paper §3.3).
    ``"stop"`` (x held in [0, 1.2] m, the velocity into an end set to 0) and ``"clip"`` are the
    other readings (chosen by the readings study, docs/readings.md).
    Every number comes from :class:`~airsled.params.RigProfile`, which names its source.

    Two models (``model``):

    - ``"ideal"``: the paper's simulator. Thrust noise: each step averages 50 force samples
      drawn from a triangular distribution of std 0.005 N (paper §3.3). The
      observation is the true state.
    - ``"realistic"`` (docs/algorithms.md): what a real rig adds — one step of actuation
      latency, hanging wires that push the sled toward the centre near either end (with extra
      variance), and the measurement chain (Sharp IR sensor with output noise, 10-bit ADC, the
      Nano's pair averages, the host's average of the newest two; velocity is the change of
      measured position over the step).

    ## Action Space

    ``Discrete(11)``: the action is an integer in ``{0, 1, ..., 10}``, the index of the motor value
    sent to the propeller's control board (paper §3.3, §4.1: 11 values 0, 10, ..., 100).

    | Num | Action                         |
    |-----|--------------------------------|
    | 0   | motor value 0 (propeller off)  |
    | k   | motor value 10·k               |
    | 10  | motor value 100 (full thrust)  |

    ## Observation Space

    The observation is a float64 ``ndarray`` with shape ``(2,)``: the state as the rig measures
    it (paper §3.3: x in [0, 1.2] m, v in [−1, 1] m/s).

    | Num | Observation        | Min  | Max | Unit |
    |-----|--------------------|------|-----|------|
    | 0   | sled position x    | 0    | 1.2 | m    |
    | 1   | sled velocity v    | −1   | 1   | m/s  |

    x = 0 is the bottom (down-track) end. The measurement can leave this box: the ideal sled
    can pass |v| = 1 m/s after a long push, and the realistic sensor chain reports noisy or
    quantised positions (an out-of-range IR reading maps beyond the top end) and velocities
    from differenced positions. **The observation is clipped into the box**, which is what the
    paper's state-space definition (and its Fourier basis over the state scaled to [0, 1]) asks
    for; the unclipped measurement is in ``info["x_measured"]``, ``info["v_measured"]``.

    ## Rewards

    r = −(x' − x*)², the negative squared distance of the next position to the target
    (paper §3.1). x' is the *measured* position, unclipped, as the host on a real rig computes
    it; on the ideal model it is the true position. The reward lies in [−0.36, 0] on the ideal
    model (slightly beyond on the realistic one when the sensor over-reads).

    ## Starting State

    ``start="rest"`` (default): at rest at ``x = start_x`` (0 by default: the first episode of a
    run starts at rest at the bottom end, a project default). ``start="uniform"``: x uniform on
    [0, 1.2] m, v = 0. ``reset(options={"x": ..., "v": ...})`` overrides either coordinate.
    A reset settles the realistic model's sensor buffers at the new state and clears its
    pending (latent) action to motor value 0.

    ## Episode End

    The task has no terminal state: the paper's episodes end by time, and its pseudo-episodic
    scheme carries the state over from one episode to the next (paper §3.1). ``terminated`` is
    always ``False``.

    Truncation: the episode is truncated after 400 steps (one training episode, 20 s), through
    ``max_episode_steps=400`` of the registration (``gymnasium.make`` adds ``TimeLimit``).
    Constructed directly, ``AirSledEnv`` never truncates.

    ## Information

    ``info`` holds ``x`` and ``v`` (the model's true state, which a real rig cannot know),
    ``x_measured`` and ``v_measured`` (the unclipped measurement); ``step`` adds ``motor`` (the
    commanded motor value) and ``motor_applied`` (the one that drove this step: the previous
    command on the realistic model with latency).

    ## Arguments

    ```python
    import gymnasium as gym
    env = gym.make("airsled:airsled/AirSled-v0", model="ideal", noise=True, start="rest",
                   start_x=0.0)  # "airsled:" imports airsled, which registers the env
    ```

    - ``model``: ``"ideal"`` or ``"realistic"``; ``None`` (default) keeps ``profile.model``,
      which is ``"ideal"`` for the default profile.
    - ``noise``: ``True`` (default) keeps the profile's noise. ``False`` gives the exact,
      noise-free dynamics: thrust noise ``"none"``; on the realistic model also sensor noise
      std 0 and wire-force std 0. The realistic model keeps its deterministic parts: latency,
      the wires' mean push, the sensor's sampling and ADC quantisation. ``noise=False`` with
      ``model="ideal"`` is eq. 10–11 exactly.
    - ``profile``: a :class:`~airsled.params.RigProfile` (default ``RigProfile()``) with every
      physical parameter; ``model`` and ``noise`` are applied on top of it.
    - ``start``, ``start_x``: see *Starting State*.
    - ``render_mode``: ``None`` or ``"rgb_array"`` (a small numpy drawing of track, target and
      sled).

    Seeding: ``reset(seed=...)`` seeds ``self.np_random``, and the rig draws all its noise from
    that generator, so a seeded episode is reproducible.

    ## Version History

    - v0: initial version (eq. 10–11 with the project's defaults; ideal and realistic models).
    """

    metadata: dict[str, Any] = {"render_modes": ["rgb_array"], "render_fps": 20}
    observation_space: spaces.Box  # (x, v): the state box of paper §3.3

    def __init__(
        self,
        model: str | None = None,
        noise: bool = True,
        profile: RigProfile | None = None,
        start: str = "rest",
        start_x: float = 0.0,
        render_mode: str | None = None,
    ) -> None:
        profile = profile or RigProfile()
        if model is not None:
            if model not in MODELS:
                raise ValueError(f"model must be one of {', '.join(MODELS)}; got {model!r}")
            profile = profile.replace(model=model)
        if not noise:
            profile = profile.replace(thrust_noise="none")
            if profile.model == "realistic":
                profile = profile.replace(sensor_noise_std=0.0, wire_accel_std=0.0)
        if start not in STARTS:
            raise ValueError(f"start must be one of {', '.join(STARTS)}; got {start!r}")
        if not 0.0 <= start_x <= profile.track_length:
            raise ValueError(
                f"start_x must be on the track [0, {profile.track_length}] m, got {start_x}"
            )
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be None or one of {self.metadata['render_modes']}; "
                f"got {render_mode!r}"
            )
        self.profile = profile
        self.noise = noise
        self.start = start
        self.start_x = float(start_x)
        self.render_mode = render_mode
        # The frame rate of the rig itself: one frame per control period.
        self.metadata = {**self.metadata, "render_fps": round(1.0 / profile.dt)}

        self.motor_values = np.asarray(profile.motor_values, dtype=np.float64)
        self.action_space = spaces.Discrete(profile.n_actions)
        self.observation_space = spaces.Box(
            low=np.array([0.0, -profile.v_max]),
            high=np.array([profile.track_length, profile.v_max]),
            dtype=np.float64,
        )
        self.rig = SimulatedRig(profile, rng=self.np_random, start_x=self.start_x)

    # ------------------------------------------------------------------------------
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        # A seed makes a new generator; the rig must draw from the env's own.
        self.rig.rng = self.np_random
        options = options or {}
        if self.start == "uniform":
            x = float(self.np_random.uniform(0.0, self.profile.track_length))
        else:
            x = self.start_x
        x = float(options.get("x", x))
        v = float(options.get("v", 0.0))
        self.rig.place(x, v)
        return self._observation(*self.rig.observe()), self._info()

    def step(
        self, action: int | np.integer
    ) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        if not self.action_space.contains(action):
            raise ValueError(f"action must be in 0..{self.profile.n_actions - 1}, got {action!r}")
        action = int(action)
        applied = action
        if self.profile.model == "realistic" and self.profile.latency_steps == 1:
            applied = int(self.rig.state[kernels.PENDING])
        x_meas, v_meas = self.rig.step(action)
        reward = float(kernels.reward(self.rig.kernel_params, x_meas))  # paper §3.1
        info = self._info()
        info["motor"] = float(self.motor_values[action])
        info["motor_applied"] = float(self.motor_values[applied])
        # No terminal state (paper §3.1): truncation comes from the registration's TimeLimit.
        return self._observation(x_meas, v_meas), reward, False, False, info

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        return self._draw()

    # ------------------------------------------------------------------------------
    def _observation(self, x: float, v: float) -> np.ndarray:
        obs = np.array([x, v], dtype=np.float64)
        return np.clip(obs, self.observation_space.low, self.observation_space.high)

    def _info(self) -> dict[str, Any]:
        x, v = self.rig.true_state()
        x_meas, v_meas = self.rig.observe()
        return {"x": x, "v": v, "x_measured": x_meas, "v_measured": v_meas}

    def _draw(self, width: int = 600, height: int = 120) -> np.ndarray:
        """Track (grey) with padded ends, target (red line), sled at its true x (blue block)."""
        img = np.full((height, width, 3), 255, dtype=np.uint8)
        margin = 20
        length = self.profile.track_length

        def column(pos: float) -> int:
            return int(round(margin + pos / length * (width - 2 * margin)))

        track_row = height * 2 // 3
        img[track_row : track_row + 4, margin : width - margin] = (120, 120, 120)
        img[track_row - 20 : track_row + 4, margin - 4 : margin] = (60, 60, 60)  # padded ends
        img[track_row - 20 : track_row + 4, width - margin : width - margin + 4] = (60, 60, 60)
        tx = column(self.profile.target)
        img[10 : track_row + 4, tx - 1 : tx + 1] = (220, 30, 30)
        x, _ = self.rig.true_state()
        sx = column(x)
        left, right = max(sx - 12, 0), min(sx + 12, width)
        img[track_row - 16 : track_row, left:right] = (30, 80, 200)
        return img


register_envs()  # importing this module registers airsled/AirSled-v0 (Gymnasium's convention)
