"""Every number of the paper and every default SPEC.md names, in one place.

Each field carries its unit and its source in ``metadata``; ``describe()`` prints them and
``docs/parameters.md`` is generated from them. Nothing else in the package hard-codes one of
these numbers: kernels receive them through :func:`RigProfile.kernel_params` and
:func:`AgentParams.kernel_params`.

Sources are cited as ``paper §x`` (Haughn et al. 2022), ``SPEC §x`` (a default the project
takes where the paper is silent), or ``datasheet`` (Sharp GP2Y0A02YK0F, ATmega328P).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field, fields
from typing import Any, NamedTuple

__all__ = [
    "AgentParams",
    "RigProfile",
    "SchemeParams",
    "RigKernelParams",
    "AgentKernelParams",
    "ParameterError",
    "describe",
    "MODELS",
    "ALGORITHMS",
    "VARIANTS",
    "SELECTIONS",
    "TRACK_ENDS",
    "VELOCITY_ESTIMATES",
    "CRITIC_STEPS",
    "STEP_SCALINGS",
    "FEATURE_CLIPS",
]

MODELS = ("ideal", "realistic")
#: The paper's three learners and three variants (its studies and tables run these nine). Every
#: learner, variant and exploration policy, these and any other, is an entry of
#: airsled.learners.registry; AgentKernelParams.algo indexes ALGORITHMS.
ALGORITHMS = ("a2c", "a2c-lambda", "ppo")
VARIANTS = ("base", "offpac", "er")
SELECTIONS = ("stochastic", "deterministic")
THRUST_NOISE = ("triangular", "gaussian", "none")
BEHAVIOUR_RATIOS = ("paper", "mixture")
PPO_RATIO_PLACEMENTS = ("advantage",)
# Readings of the paper where it is ambiguous (docs/algorithms.md "Readings"); the first of
# each is today's behaviour and the default until the readings study chooses.
TRACK_ENDS = ("stop", "bounce", "clip")
VELOCITY_ESTIMATES = ("difference", "true")
CRITIC_STEPS = ("alpha", "fixed")
STEP_SCALINGS = ("none", "fourier")
FEATURE_CLIPS = ("clip", "none")


class ParameterError(ValueError):
    """A parameter value is out of its domain; the message says which and how to fix it."""


def _p(default: Any, unit: str, source: str, doc: str, **kw: Any) -> Any:
    return field(default=default, metadata={"unit": unit, "source": source, "doc": doc, **kw})


# --------------------------------------------------------------------------------------
# The rig: everything physical. One profile describes one rig (issue: rig profiles).
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class RigProfile:
    """Physical parameters of the air-sled rig and its simulation models (SPEC §1, §6)."""

    # Track and task ---------------------------------------------------------------
    track_length: float = _p(1.2, "m", "paper §3.3", "usable track, x in [0, track_length]")
    target: float = _p(0.6, "m", "paper §3.3", "target position x*")
    v_max: float = _p(1.0, "m/s", "paper §3.3", "velocity range [-v_max, v_max] of the state")
    dt: float = _p(0.05, "s", "paper §3.3", "control period (20 Hz)")
    gravity: float = _p(0.52, "m/s^2", "paper §3.3, eq. 10-11", "G, down-track gravity on 10°")
    mass: float = _p(0.170, "kg", "paper §3.3", "sled mass, turns force into acceleration")
    n_actions: int = _p(11, "-", "paper §3.3", "motor values 0, 10, ..., motor_max")
    motor_max: float = _p(100.0, "motor units", "paper §3.3, §4.1", "largest motor value")

    # The track's ends (a reading: the paper does not say how its simulation treated them) --
    track_ends: str = _p(
        "bounce",
        "-",
        "paper §4.1 'we included padding at either end of the air-track'; simulation not "
        "stated: reading chosen by the readings study (docs/algorithms.md, docs/readings.md)",
        "stop: x held in [0, L], velocity into the end set to 0 (no speed limit); bounce: "
        "velocity reversed and scaled by the restitution, overshoot reflected and scaled by it, "
        "speed limited to speed_limit; clip: x held at the end, velocity kept, speed limited",
        choices=TRACK_ENDS,
    )
    restitution: float = _p(
        1.0,
        "-",
        "reading: the paper's simulator models no padding, so its ends return the sled "
        "elastically (readings study, docs/algorithms.md)",
        "e of track_ends = bounce on the ideal model: the speed after the bounce is e × the "
        "speed before, e in (0, 1]",
    )
    rig_restitution: float = _p(
        0.5,
        "-",
        "assumed: a padded bumper (paper §4.1 'padding'); calibratable; closest to Table 2 of "
        "the values tried (docs/rig-fit.md)",
        "e of track_ends = bounce on the realistic model (the rig's padded ends; also the "
        "virtual rig and the firmware-in-the-loop plant), e in (0, 1]",
    )
    speed_limit: float = _p(
        1.0,
        "m/s",
        "paper §3.3 'velocities falling between -1 and 1 meters per second'",
        "the speed is clamped to this every step under track_ends = bounce or clip (not stop)",
    )

    # Thrust curve a(m) = a_max (1 - exp(-m / tau)) ----------------------------------
    thrust_a_max: float = _p(0.85, "m/s^2", "SPEC §1 default (Fig. 2 shape)", "asymptotic thrust")
    thrust_tau: float = _p(
        100.0 / math.log(10.0),
        "motor units",
        "SPEC §1 default: 90 % of a_max at m = 100",
        "thrust-curve scale",
    )

    # Thrust noise -------------------------------------------------------------------
    thrust_noise: str = _p(
        "triangular",
        "-",
        "paper §3.3; SPEC §1",
        "per-sample distribution: triangular (paper), gaussian (the CLT limit), none",
        choices=THRUST_NOISE,
    )
    thrust_noise_std: float = _p(
        0.005, "N", "paper §3.3 (units not printed, read as N)", "std of one raw force sample"
    )
    thrust_noise_mode: float = _p(
        0.5, "-", "SPEC §1 default (symmetric)", "triangular shape c in [0, 1] (scipy.stats.triang)"
    )
    thrust_sample_rate: float = _p(
        1000.0, "Hz", "paper §3.3", "force sampling rate: one step averages dt*rate samples"
    )

    # Model selection ----------------------------------------------------------------
    model: str = _p(
        "ideal", "-", "issue #2", "ideal (paper's simulator) or realistic", choices=MODELS
    )

    # Realistic model: the infrared sensor (SPEC §6) --------------------------------
    sensor_k: float = _p(
        0.4846, "V*m", "datasheet fit: 2.5 V at 0.2 m, 0.4 V at 1.5 m", "V(d) = k/d + V0"
    )
    sensor_v0: float = _p(0.077, "V", "datasheet fit (same two points)", "offset V0 of V(d)")
    sensor_offset: float = _p(
        0.20, "m", "SPEC §6 (x = 0 at least 20 cm from the sensor)", "distance d = x + offset"
    )
    sensor_noise_std: float = _p(
        0.005, "V", "assumed: ~1 ADC step with a supply capacitor (SPEC §6)", "output noise"
    )
    sensor_period: float = _p(0.038, "s", "datasheet timing chart (38 ± 10 ms)", "update period")
    adc_period: float = _p(
        0.010, "s", "firmware default (issue #4)", "Nano samples the sensor every adc_period"
    )
    adc_vref: float = _p(5.0, "V", "ATmega328P datasheet (AVCC reference)", "ADC reference")
    adc_bits: int = _p(10, "bit", "ATmega328P datasheet", "ADC resolution")
    pair_average: int = _p(2, "samples", "paper §4.1", "the Nano averages this many samples")
    host_average: int = _p(2, "pairs", "paper §4.1", "the host averages the newest this many")
    max_bad_step_share: float = _p(
        0.01,
        "fraction of steps",
        "project default (issue #11): 1 step in 100, where the paper reports none lost",
        "a physical-rig run with more missing or over-run steps than this is flagged degraded",
    )

    # Realistic model: hanging wires push toward the centre near both ends (paper §4.1)
    wire_zone: float = _p(0.20, "m", "assumed (paper §4.1 qualitative)", "width of each end zone")
    wire_accel: float = _p(
        0.15, "m/s^2", "assumed (~30 % of G; paper §4.1 qualitative)", "push at the very end"
    )
    wire_accel_std: float = _p(
        0.05, "m/s^2", "assumed (paper §4.1: 'greater variance')", "variability in the zones"
    )

    # Realistic model: how the host gets the velocity ------------------------------
    velocity_estimate: str = _p(
        "difference",
        "-",
        "paper §4.1 'Distance gauged by the infrared sensor is used to calculate the velocity'",
        "realistic model only (ideal ignores it): difference (change of the measured position "
        "over the step) or true (the true velocity: a perfect velocity sensor)",
        choices=VELOCITY_ESTIMATES,
    )

    # Realistic model: actuation latency -------------------------------------------
    latency_steps: int = _p(
        1, "steps", "issue #2 (serial + motor board)", "an action takes effect this many steps late"
    )

    def __post_init__(self) -> None:
        _check_choices(self)
        positive = (
            "track_length dt gravity mass motor_max thrust_a_max thrust_tau thrust_sample_rate "
            "sensor_k sensor_period adc_period adc_vref wire_zone"
        )
        for name in positive.split():
            if not getattr(self, name) > 0:
                raise ParameterError(f"{name} must be > 0, got {getattr(self, name)!r}")
        if not 0.0 < self.target < self.track_length:
            raise ParameterError(
                f"target must lie inside the track (0, {self.track_length}), got {self.target}"
            )
        if self.n_actions < 2:
            raise ParameterError(f"n_actions must be >= 2, got {self.n_actions}")
        if self.thrust_noise_std < 0 or self.sensor_noise_std < 0 or self.wire_accel_std < 0:
            raise ParameterError("noise standard deviations must be >= 0")
        if not 0.0 <= self.thrust_noise_mode <= 1.0:
            raise ParameterError(
                f"thrust_noise_mode must be in [0, 1], got {self.thrust_noise_mode}"
            )
        if self.latency_steps not in (0, 1):
            raise ParameterError(f"latency_steps must be 0 or 1, got {self.latency_steps}")
        if not 0.0 <= self.max_bad_step_share <= 1.0:
            raise ParameterError(
                f"max_bad_step_share must be a fraction in [0, 1], got {self.max_bad_step_share}"
            )
        if self.pair_average < 1 or self.host_average < 1:
            raise ParameterError("pair_average and host_average must be >= 1")
        if self.pair_average * self.host_average * self.adc_period > self.dt + 1e-12:
            raise ParameterError(
                "pair_average * host_average * adc_period must fit in one step dt "
                f"({self.pair_average}*{self.host_average}*{self.adc_period} > {self.dt})"
            )
        if 2 * self.wire_zone > self.track_length:
            raise ParameterError("wire_zone must be at most half the track length")
        for name in ("restitution", "rig_restitution"):
            if not 0.0 < getattr(self, name) <= 1.0:
                raise ParameterError(
                    f"{name} must be in (0, 1] (1 = elastic), got {getattr(self, name)!r}"
                )
        if not self.speed_limit > 0.0:
            raise ParameterError(f"speed_limit must be > 0 m/s, got {self.speed_limit!r}")

    # ----------------------------------------------------------------------------
    @property
    def motor_values(self) -> tuple[float, ...]:
        """The discrete action set: motor values 0 ... motor_max, evenly spaced."""
        step = self.motor_max / (self.n_actions - 1)
        return tuple(i * step for i in range(self.n_actions))

    def thrust(self, motor: float) -> float:
        """Mean propeller acceleration a(m) in m/s^2 (SPEC §1 thrust curve)."""
        return self.thrust_a_max * (1.0 - math.exp(-motor / self.thrust_tau))

    def kernel_params(self) -> RigKernelParams:
        """The flat, numba-friendly view the compiled kernels take."""
        return RigKernelParams(
            track_length=float(self.track_length),
            target=float(self.target),
            v_max=float(self.v_max),
            dt=float(self.dt),
            gravity=float(self.gravity),
            mass=float(self.mass),
            n_actions=int(self.n_actions),
            motor_max=float(self.motor_max),
            track_ends=TRACK_ENDS.index(self.track_ends),
            restitution=float(
                self.rig_restitution if self.model == "realistic" else self.restitution
            ),
            speed_limit=float(self.speed_limit),
            thrust_a_max=float(self.thrust_a_max),
            thrust_tau=float(self.thrust_tau),
            thrust_noise=THRUST_NOISE.index(self.thrust_noise),
            thrust_noise_std=float(self.thrust_noise_std),
            thrust_noise_mode=float(self.thrust_noise_mode),
            thrust_sample_rate=float(self.thrust_sample_rate),
            realistic=int(self.model == "realistic"),
            sensor_k=float(self.sensor_k),
            sensor_v0=float(self.sensor_v0),
            sensor_offset=float(self.sensor_offset),
            sensor_noise_std=float(self.sensor_noise_std),
            sensor_period=float(self.sensor_period),
            adc_period=float(self.adc_period),
            adc_vref=float(self.adc_vref),
            adc_levels=int(2**self.adc_bits),
            pair_average=int(self.pair_average),
            host_average=int(self.host_average),
            wire_zone=float(self.wire_zone),
            wire_accel=float(self.wire_accel),
            wire_accel_std=float(self.wire_accel_std),
            latency_steps=int(self.latency_steps),
            true_velocity=int(self.velocity_estimate == "true"),
        )

    def replace(self, **changes: Any) -> RigProfile:
        return dataclasses.replace(self, **changes)


class RigKernelParams(NamedTuple):
    """RigProfile flattened for numba (strings become integer codes)."""

    track_length: float
    target: float
    v_max: float
    dt: float
    gravity: float
    mass: float
    n_actions: int
    motor_max: float
    track_ends: int  # index into TRACK_ENDS
    restitution: float  # rig_restitution on the realistic model, else restitution
    speed_limit: float
    thrust_a_max: float
    thrust_tau: float
    thrust_noise: int  # index into THRUST_NOISE
    thrust_noise_std: float
    thrust_noise_mode: float
    thrust_sample_rate: float
    realistic: int
    sensor_k: float
    sensor_v0: float
    sensor_offset: float
    sensor_noise_std: float
    sensor_period: float
    adc_period: float
    adc_vref: float
    adc_levels: int
    pair_average: int
    host_average: int
    wire_zone: float
    wire_accel: float
    wire_accel_std: float
    latency_steps: int
    true_velocity: int  # velocity_estimate == "true"


# --------------------------------------------------------------------------------------
# The learner (paper §2.1, §4.2, Table 1)
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class AgentParams:
    """Learner hyper-parameters (Table 1 as read in SPEC §4)."""

    alpha: float = _p(0.01, "-", "Table 1 (simulation)", "common learning rate α")
    alpha_rig: float = _p(
        1e-3, "-", "Table 1 footnote b ('10e-4' read as 1e-3), SPEC §4", "α on the rig study"
    )
    alpha_op_factor: float = _p(3.0, "× α", "Table 1", "Off-PAC rate α_OP = factor × α")
    alpha_er_factor_a2c: float = _p(0.2, "× α", "Table 1", "ER rate for A2C and A2C(λ)")
    alpha_er_factor_ppo: float = _p(0.1, "× α", "Table 1", "ER rate for PPO")
    lambda_w: float = _p(0.4, "-", "Table 1", "critic trace decay λ_w (A2C(λ))")
    lambda_theta: float = _p(0.4, "-", "Table 1", "actor trace decay λ_θ (A2C(λ))")
    gamma: float = _p(1.0, "-", "paper §2.1", "discount γ")
    clip_epsilon: float = _p(0.2, "-", "paper §2.1, Table 1", "PPO clip ε")
    ppo_epochs: int = _p(
        4,
        "passes",
        "paper §2.1 eq. 9 and Algorithm 1 (updates every step; passes not stated): reading "
        "(docs/algorithms.md)",
        "optimisation passes of the clipped objective per step, >= 1 (with 1 the ratio is 1, "
        "the clip never binds and PPO's actor step is A2C's: a reading, not a bug)",
    )
    epsilon: float = _p(0.1, "-", "paper §3.1, §4.2", "ε of deterministic ε-greedy selection")
    behaviour_ratio: str = _p(
        "paper",
        "-",
        "paper eq. 12, §4.2 (π_b = 1 greedy, 1/11 random): reading (docs/algorithms.md)",
        "π_b of eq. 12: 'paper' (1 greedy, 1/11 random) or 'mixture' (exact ε-greedy prob.)",
        choices=BEHAVIOUR_RATIOS,
    )
    fourier_order: int = _p(3, "-", "paper §2.1", "order of the Fourier cosine basis")
    replay_critic: bool = _p(
        False,
        "-",
        "Algorithm 1 updates θ only; §3.2 'an update similar to that which we performed when "
        "using Off-PAC': reading (docs/algorithms.md)",
        "also update w on replayed samples (at ER's critic rate)",
    )
    episode_end: str = _p(
        "terminal",
        "-",
        "paper §1 'imitate the episodic style', §2.1 γ = 1: reading (docs/algorithms.md)",
        "last step of a training episode: 'terminal' (v(S') = 0) or 'bootstrap' (continuing)",
        choices=("terminal", "bootstrap"),
    )
    init_weight: float = _p(0.0, "-", "paper §3.1 (optimistic zero init)", "initial θ and w")
    critic_step: str = _p(
        "alpha",
        "-",
        "paper eq. 1-2 'where α is the learning rate'; Table 1's unlabelled '0.01' row: reading "
        "(docs/algorithms.md)",
        "critic's rate: 'alpha' (equal to α, incl. α_rig on the rig study) or 'fixed' "
        "(critic_alpha while α changes); Off-PAC's and ER's critic rates are their factor × it",
        choices=CRITIC_STEPS,
    )
    critic_alpha: float = _p(
        0.01, "-", "Table 1 (the '0.01' row, read as the critic's rate)", "critic rate if fixed"
    )
    step_scaling: str = _p(
        "none",
        "-",
        "paper §2.1 '3rd order Fourier cosine basis functions [23]' (Konidaris et al. 2011 "
        "recommend α_i = α/‖c_i‖): reading (docs/algorithms.md)",
        "per-feature step sizes: 'none' or 'fourier' (feature i's step is α/‖c_i‖, α for c = 0; "
        "critic and actor)",
        choices=STEP_SCALINGS,
    )
    feature_clip: str = _p(
        "clip",
        "-",
        "paper §3.3 'velocities falling between -1 and 1 meters per second' (what a state "
        "outside the box gets is not stated): reading (docs/algorithms.md)",
        "scaled state before the basis: 'clip' into [0, 1] or 'none' (the periodic basis "
        "aliases a state outside the box)",
        choices=FEATURE_CLIPS,
    )

    def __post_init__(self) -> None:
        _check_choices(self)
        for name in ("alpha", "alpha_rig"):
            if not getattr(self, name) > 0:
                raise ParameterError(f"{name} must be > 0, got {getattr(self, name)!r}")
        for name in ("alpha_op_factor", "alpha_er_factor_a2c", "alpha_er_factor_ppo"):
            if getattr(self, name) < 0:
                raise ParameterError(f"{name} must be >= 0, got {getattr(self, name)!r}")
        for name in ("lambda_w", "lambda_theta", "gamma", "epsilon"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ParameterError(f"{name} must be in [0, 1], got {getattr(self, name)!r}")
        if not 0.0 < self.clip_epsilon < 1.0:
            raise ParameterError(f"clip_epsilon must be in (0, 1), got {self.clip_epsilon}")
        if self.ppo_epochs < 1:
            raise ParameterError(f"ppo_epochs must be >= 1, got {self.ppo_epochs}")
        if not self.critic_alpha > 0:
            raise ParameterError(f"critic_alpha must be > 0, got {self.critic_alpha!r}")
        if not 1 <= self.fourier_order <= 12:
            raise ParameterError(f"fourier_order must be in 1..12, got {self.fourier_order}")

    def n_features(self, state_dim: int = 2) -> int:
        return (self.fourier_order + 1) ** state_dim

    def kernel_params(self, algo: str, variant: str, selection: str) -> AgentKernelParams:
        """The parameters of the actor-critic ``algo`` (one of the paper's ALGORITHMS) with
        exploration-episode update ``variant``, resolved for its kernels
        (airsled.learners.actor_critic)."""
        if algo not in ALGORITHMS:
            raise ParameterError(
                f"unknown algorithm {algo!r}; choose one of {', '.join(ALGORITHMS)}"
            )
        if variant not in VARIANTS:
            raise ParameterError(
                f"unknown variant {variant!r}; choose one of {', '.join(VARIANTS)}"
            )
        if selection not in SELECTIONS:
            raise ParameterError(
                f"unknown selection {selection!r}; choose one of {', '.join(SELECTIONS)}"
            )
        er = self.alpha_er_factor_ppo if algo == "ppo" else self.alpha_er_factor_a2c
        lam = algo == "a2c-lambda"
        critic = self.alpha if self.critic_step == "alpha" else self.critic_alpha
        return AgentKernelParams(
            algo=ALGORITHMS.index(algo),
            variant=VARIANTS.index(variant),
            deterministic=int(selection == "deterministic"),
            alpha=float(self.alpha),
            alpha_op=float(self.alpha_op_factor * self.alpha),
            alpha_er=float(er * self.alpha),
            lambda_w=float(self.lambda_w if lam else 0.0),
            lambda_theta=float(self.lambda_theta if lam else 0.0),
            gamma=float(self.gamma),
            clip_epsilon=float(self.clip_epsilon),
            ppo_epochs=int(self.ppo_epochs),
            epsilon=float(self.epsilon),
            mixture_ratio=int(self.behaviour_ratio == "mixture"),
            fourier_order=int(self.fourier_order),
            replay_critic=int(self.replay_critic),
            terminal_at_end=int(self.episode_end == "terminal"),
            alpha_critic=float(critic),
            alpha_op_critic=float(self.alpha_op_factor * critic),
            alpha_er_critic=float(er * critic),
            fourier_steps=int(self.step_scaling == "fourier"),
            clip_features=int(self.feature_clip == "clip"),
        )

    def replace(self, **changes: Any) -> AgentParams:
        return dataclasses.replace(self, **changes)


class AgentKernelParams(NamedTuple):
    """AgentParams resolved for one actor-critic (algorithm, variant, selection), flattened for
    numba: the type that selects the actor-critic's kernels (airsled.learners.actor_critic)."""

    algo: int  # index into ALGORITHMS: the update of a training step
    variant: int  # index into VARIANTS (the exploration-episode update has its own type)
    deterministic: int
    alpha: float
    alpha_op: float
    alpha_er: float
    lambda_w: float
    lambda_theta: float
    gamma: float
    clip_epsilon: float
    ppo_epochs: int
    epsilon: float
    mixture_ratio: int
    fourier_order: int
    replay_critic: int
    terminal_at_end: int
    alpha_critic: float  # the critic's rate of the base update (critic_step)
    alpha_op_critic: float  # Off-PAC's critic rate
    alpha_er_critic: float  # ER's critic rate (replay_critic)
    fourier_steps: int  # step_scaling == "fourier"
    clip_features: int  # feature_clip == "clip"


# --------------------------------------------------------------------------------------
# The pseudo-episodic scheme (paper §3.1-3.3, Algorithm 1)
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class SchemeParams:
    """Schedule, safety zone and replay sizes of Algorithm 1."""

    n_episodes: int = _p(
        101, "episodes", "paper §3.3", "episodes per run (even: train, odd: explore)"
    )
    train_steps: int = _p(400, "steps", "paper §3.3", "steps of a training episode (20 s)")
    explore_steps: int = _p(200, "steps", "paper §3.1", "steps of an exploration episode")
    test_every: int = _p(4, "episodes", "paper §3.3", "test episodes are 0, 4, 8, ...")
    first_explore_half: str = _p(
        "low",
        "-",
        "paper §3.1 'By alternating between these two action spaces for each exploration "
        "episode' (order not stated): reading (docs/algorithms.md)",
        "half used by episode 1: 'low' (six lowest motor values) or 'high'; the half before "
        "the test episodes 4, 8, ... is the other one (low: they follow a high half)",
        choices=("low", "high"),
    )
    explore_half_size: int = _p(6, "actions", "paper §3.1", "actions in each exploration half")
    safety_distance: float = _p(0.05, "m", "paper §3.1", "safety zone at either end")
    safety_velocity: float = _p(0.1, "m/s", "paper §3.1", "speed toward the centre that exempts")
    replay_episodes: int = _p(5, "episodes", "paper §3.2", "replay buffer holds this many episodes")
    replay_draws: int = _p(10, "samples", "paper §3.2", "replayed quadruples per exploration step")
    start_x: float = _p(0.0, "m", "issue #2", "the first episode of a run starts at rest here")

    def __post_init__(self) -> None:
        _check_choices(self)
        for name in (
            "n_episodes",
            "train_steps",
            "explore_steps",
            "test_every",
            "replay_episodes",
            "replay_draws",
            "explore_half_size",
        ):
            if getattr(self, name) < 1:
                raise ParameterError(f"{name} must be >= 1, got {getattr(self, name)!r}")
        if self.test_every % 2:
            raise ParameterError(
                f"test_every must be even (tests are training episodes), got {self.test_every}"
            )
        if self.safety_distance < 0 or self.safety_velocity < 0:
            raise ParameterError("safety_distance and safety_velocity must be >= 0")

    def replace(self, **changes: Any) -> SchemeParams:
        return dataclasses.replace(self, **changes)

    @property
    def test_episodes(self) -> tuple[int, ...]:
        return tuple(range(0, self.n_episodes, self.test_every))

    def episode_kind(self, episode: int) -> str:
        if episode % 2:
            return "explore"
        return "test" if episode % self.test_every == 0 else "train"


#: the largest integer parameter accepted: the compiled kernels take 64-bit integers
_INT_LIMIT = 2**53


def _check_finite(obj: Any) -> None:
    """Every float field finite and every int field within 64-bit range (issue #11): an ``inf``
    or ``nan`` that passes ``> 0`` checks would otherwise reach the kernels and yield NaNs."""
    for f in fields(obj):
        value = getattr(obj, f.name)
        if isinstance(value, bool) or not isinstance(value, int | float):
            continue
        if isinstance(value, float) and not math.isfinite(value):
            raise ParameterError(f"{f.name} must be a finite number, got {value!r}")
        if isinstance(value, int) and abs(value) > _INT_LIMIT:
            raise ParameterError(f"{f.name} must be at most {_INT_LIMIT:,} in size, got {value!r}")


def _check_choices(obj: Any) -> None:
    _check_finite(obj)  # every parameter class calls this first: one place for the generic check
    for f in fields(obj):
        choices = f.metadata.get("choices")
        if choices is not None and getattr(obj, f.name) not in choices:
            raise ParameterError(
                f"{f.name} must be one of {', '.join(map(str, choices))}; "
                f"got {getattr(obj, f.name)!r}"
            )


def describe(cls: type) -> list[dict[str, Any]]:
    """Rows of (name, default, unit, source, doc) for a parameter dataclass."""
    rows = []
    for f in fields(cls):
        rows.append(
            {
                "name": f.name,
                "default": f.default,
                "unit": f.metadata.get("unit", ""),
                "source": f.metadata.get("source", ""),
                "doc": f.metadata.get("doc", ""),
            }
        )
    return rows
