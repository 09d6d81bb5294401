"""Every number of the paper and every default the project takes, in one place.

Each field carries its unit and its source in ``metadata``; ``describe()`` prints them and
``docs/parameters.md`` is generated from them. Nothing else in the package hard-codes one of
these numbers: kernels receive them through :func:`RigProfile.kernel_params` and
:func:`AgentParams.kernel_params`.

Sources are cited as ``paper §x`` / ``eq. n`` / ``Table n`` / ``Fig. n`` (Haughn et al. 2022;
docs/paper.md), ``project default`` or ``assumed`` (a choice the project makes where the paper
is silent, with the docs page that explains it), or ``datasheet`` (Sharp GP2Y0A02YK0F,
ATmega328P).
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass, field, fields
from types import MappingProxyType
from typing import TYPE_CHECKING, Any, NamedTuple, TypeAlias, cast

if TYPE_CHECKING:
    import numpy as np

__all__ = [
    "AgentParams",
    "RigProfile",
    "SchemeParams",
    "RigKernelParams",
    "AgentKernelParams",
    "ParameterError",
    "Range",
    "check_together",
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
    "FloatArray",
    "IntArray",
    "ObsArray",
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


# The array types of the kernels' arguments, for annotations only (strings: params imports no
# numpy). numpy.typing.NDArray with a shape of ints (NDArray's is Any): ``a.shape[0]`` is an int.
#: an array of float64 (features, weights, traces, probabilities, the rig state)
FloatArray: TypeAlias = "np.ndarray[tuple[int, ...], np.dtype[np.float64]]"
#: an array of int64 (stored actions, a ring buffer's count and position)
IntArray: TypeAlias = "np.ndarray[tuple[int, ...], np.dtype[np.int64]]"
#: an observation as a learner's kernels take it: a float array of any precision (a Gymnasium
#: env's float32 too; the kernels compute in float64 either way)
ObsArray: TypeAlias = "np.ndarray[tuple[int, ...], np.dtype[np.floating]]"


class ParameterError(ValueError):
    """A parameter value is out of its domain; the message says which and how to fix it."""


def _p(default: Any, unit: str, source: str, doc: str, **kw: Any) -> Any:
    return field(default=default, metadata={"unit": unit, "source": source, "doc": doc, **kw})


class Range(NamedTuple):
    """The physical range of a numeric parameter, in its unit: ``low`` to ``high``, each end
    included unless open, and why (one phrase). Every numeric field has one (in its metadata,
    ``"range"``); the dataclasses check it before anything runs, and ``airsled params`` shows
    it. The ranges also bound the work of one step (force samples, sensor and ADC updates,
    PPO passes, replayed samples), so that no accepted configuration makes a step endless."""

    low: float
    high: float
    why: str
    low_open: bool = False
    high_open: bool = False

    def contains(self, value: float) -> bool:
        above = value > self.low if self.low_open else value >= self.low
        below = value < self.high if self.high_open else value <= self.high
        return bool(above and below)

    def interval(self) -> str:
        """``(0, 10]``: brackets include an end, parentheses exclude it."""
        return (
            f"{'(' if self.low_open else '['}{_number(self.low)}, "
            f"{_number(self.high)}{')' if self.high_open else ']'}"
        )


def _number(value: float) -> str:
    if float(value).is_integer() and abs(value) < 1e7:
        return str(int(value))
    return f"{value:g}".replace("e+0", "e").replace("e-0", "e-").replace("e+", "e")


def _closed(low: float, high: float, why: str) -> Range:
    return Range(low, high, why)


def _above(low: float, high: float, why: str) -> Range:
    """``(low, high]``: above ``low``, at most ``high``."""
    return Range(low, high, why, low_open=True)


def _set_ranges(cls: type, ranges: dict[str, Range]) -> None:
    """Put each field's :class:`Range` into its metadata (next to unit, source and doc)."""
    by_name = {f.name: f for f in fields(cls)}
    for name, bounds in ranges.items():
        f = by_name[name]
        # every field given a range has a number as its default
        if not bounds.contains(cast(float, f.default)):
            raise AssertionError(f"{cls.__name__}.{name}: the default lies outside its range")
        f.metadata = MappingProxyType({**f.metadata, "range": bounds})


# --------------------------------------------------------------------------------------
# The rig: everything physical. One profile describes one rig (docs/calibration.md).
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class RigProfile:
    """Physical parameters of the air-sled rig and its simulation models (paper §3.3, §4.1;
    the realistic model: docs/algorithms.md)."""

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
    thrust_a_max: float = _p(
        0.85, "m/s^2", "project default: Fig. 2's shape (docs/algorithms.md)", "asymptotic thrust"
    )
    thrust_tau: float = _p(
        100.0 / math.log(10.0),
        "motor units",
        "project default: 90 % of a_max at m = 100 (paper §3.3, Fig. 2)",
        "thrust-curve scale",
    )

    # Thrust noise -------------------------------------------------------------------
    thrust_noise: str = _p(
        "triangular",
        "-",
        "paper §3.3",
        "per-sample distribution: triangular (paper), gaussian (the CLT limit), none",
        choices=THRUST_NOISE,
    )
    thrust_noise_std: float = _p(
        0.005, "N", "paper §3.3 (units not printed, read as N)", "std of one raw force sample"
    )
    thrust_noise_mode: float = _p(
        0.5,
        "-",
        "project default (symmetric; paper §3.3 gives no shape)",
        "triangular shape c in [0, 1] (scipy.stats.triang)",
    )
    thrust_sample_rate: float = _p(
        1000.0, "Hz", "paper §3.3", "force sampling rate: one step averages dt*rate samples"
    )

    # Model selection ----------------------------------------------------------------
    model: str = _p(
        "ideal",
        "-",
        "project choice (docs/algorithms.md, the rig models)",
        "ideal (paper's simulator) or realistic",
        choices=MODELS,
    )

    # Realistic model: the infrared sensor (docs/algorithms.md) ----------------------
    sensor_k: float = _p(
        0.4846, "V*m", "datasheet fit: 2.5 V at 0.2 m, 0.4 V at 1.5 m", "V(d) = k/d + V0"
    )
    sensor_v0: float = _p(0.077, "V", "datasheet fit (same two points)", "offset V0 of V(d)")
    sensor_offset: float = _p(
        0.20,
        "m",
        "datasheet range 20-150 cm: x = 0 at least 20 cm from the sensor",
        "distance d = x + offset",
    )
    sensor_noise_std: float = _p(
        0.005, "V", "assumed: ~1 ADC step with a supply capacitor", "output noise"
    )
    sensor_period: float = _p(0.038, "s", "datasheet timing chart (38 ± 10 ms)", "update period")
    adc_period: float = _p(
        0.010,
        "s",
        "firmware default (docs/firmware.md)",
        "Nano samples the sensor every adc_period",
    )
    adc_vref: float = _p(5.0, "V", "ATmega328P datasheet (AVCC reference)", "ADC reference")
    adc_bits: int = _p(10, "bit", "ATmega328P datasheet", "ADC resolution")
    pair_average: int = _p(2, "samples", "paper §4.1", "the Nano averages this many samples")
    host_average: int = _p(2, "pairs", "paper §4.1", "the host averages the newest this many")
    max_bad_step_share: float = _p(
        0.01,
        "fraction of steps",
        "project default: 1 step in 100, where the paper reports none lost (docs/protocol.md)",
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
        1,
        "steps",
        "assumed: the serial link and motor board (paper §4.1; docs/algorithms.md)",
        "an action takes effect this many steps late",
    )

    def __post_init__(self) -> None:
        _check_choices(self)  # every field's type, finiteness and range (RIG_RANGES)
        if not 0.0 < self.target < self.track_length:
            raise ParameterError(
                f"target must lie inside the track (0, track_length = {self.track_length}) m, "
                f"got {self.target}"
            )
        if self.pair_average * self.host_average * self.adc_period > self.dt + 1e-12:
            raise ParameterError(
                "pair_average * host_average * adc_period must fit in one step dt "
                f"({self.pair_average}*{self.host_average}*{self.adc_period} > {self.dt})"
            )
        if 2 * self.wire_zone > self.track_length:
            raise ParameterError(
                f"wire_zone must be at most half of track_length = {self.track_length} m, got "
                f"{self.wire_zone}"
            )

    # ----------------------------------------------------------------------------
    @property
    def motor_values(self) -> tuple[float, ...]:
        """The discrete action set: motor values 0 ... motor_max, evenly spaced."""
        step = self.motor_max / (self.n_actions - 1)
        return tuple(i * step for i in range(self.n_actions))

    def thrust(self, motor: float) -> float:
        """Mean propeller acceleration a(m) in m/s^2 (the project's curve for Fig. 2)."""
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


#: The physical range of every numeric field of :class:`RigProfile` (in its unit). Besides
#: these, a profile holds target < track_length, 2 wire_zone <= track_length and
#: pair_average * host_average * adc_period <= dt; and a run, start_x <= track_length and
#: explore_half_size <= n_actions (:func:`check_together`).
RIG_RANGES: dict[str, Range] = {
    "track_length": _above(0, 100, "an air track of at most 100 m"),
    "target": _above(0, 100, "a place on the track, below track_length"),
    "v_max": _above(0, 100, "the state's velocity box [-v_max, v_max] needs a width"),
    "dt": _closed(1e-3, 10, "a control period between 1 ms and 10 s"),
    "gravity": _above(0, 9.81, "G = g sin(incline), at most g"),
    "mass": _above(0, 100, "a sled of at most 100 kg"),
    "n_actions": _closed(2, 1000, "at least two motor values, at most 1000"),
    "motor_max": _above(0, 255, "a MOTOR command is one byte (docs/protocol.md §4.5)"),
    "restitution": _above(0, 1, "a bounce keeps at most the speed the sled hit the end with"),
    "rig_restitution": _above(0, 1, "a bounce keeps at most the speed the sled hit the end with"),
    "speed_limit": _above(0, 100, "a speed limit of at most 100 m/s"),
    "thrust_a_max": _above(0, 100, "a propeller of at most about 10 g"),
    "thrust_tau": _above(0, 1e6, "a thrust-curve scale of at most 1e6 motor units"),
    "thrust_noise_std": _closed(0, 10, "a force noise of at most 10 N"),
    "thrust_noise_mode": _closed(0, 1, "the triangle's peak lies between its ends"),
    "thrust_sample_rate": _above(0, 1e5, "with dt <= 10 s, at most 1e6 force samples per step"),
    "sensor_k": _above(0, 100, "a sensor curve of at most 100 V*m"),
    "sensor_v0": _closed(-10, 10, "an output offset within ±10 V"),
    "sensor_offset": _above(0, 10, "the sensor sits below x = 0, so d = x + offset > 0"),
    "sensor_noise_std": _closed(0, 10, "an output noise of at most 10 V"),
    "sensor_period": _closed(1e-4, 10, "with dt <= 10 s, at most 1e5 sensor updates per step"),
    "adc_period": _closed(1e-4, 10, "with dt <= 10 s, at most 1e5 ADC samples per step"),
    "adc_vref": _above(0, 100, "a reference of at most 100 V"),
    "adc_bits": _closed(1, 24, "an ADC of 1 to 24 bits"),
    "pair_average": _closed(1, 1000, "at most 1000 samples per pair average"),
    "host_average": _closed(1, 8, "the host keeps the newest 8 pair averages"),
    "max_bad_step_share": _closed(0, 1, "a fraction"),
    "wire_zone": _above(0, 50, "an end zone of at most half the track"),
    "wire_accel": _closed(0, 100, "a push toward the centre of at most 100 m/s^2"),
    "wire_accel_std": _closed(0, 100, "a variability of at most 100 m/s^2"),
    "latency_steps": _closed(0, 1, "none or one step of actuation latency"),
}
_set_ranges(RigProfile, RIG_RANGES)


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
    """Learner hyper-parameters (Table 1, as read in docs/paper.md)."""

    alpha: float = _p(0.01, "-", "Table 1 (simulation)", "common learning rate α")
    alpha_rig: float = _p(
        1e-3, "-", "Table 1 footnote b and paper §5 ('10e-4' read as 1e-3)", "α on the rig study"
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
        _check_choices(self)  # every field's type, finiteness and range (AGENT_RANGES)

    def n_features(self, state_dim: int = 2) -> int:
        size: int = (self.fourier_order + 1) ** state_dim  # int ** int is typed Any
        return size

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


#: The range of every numeric field of :class:`AgentParams`.
AGENT_RANGES: dict[str, Range] = {
    "alpha": _above(0, 1000, "a step size; far below 1000 every run diverges"),
    "alpha_rig": _above(0, 1000, "a step size; far below 1000 every run diverges"),
    "alpha_op_factor": _closed(0, 100, "a rate of at most 100 α"),
    "alpha_er_factor_a2c": _closed(0, 100, "a rate of at most 100 α"),
    "alpha_er_factor_ppo": _closed(0, 100, "a rate of at most 100 α"),
    "lambda_w": _closed(0, 1, "a trace decay"),
    "lambda_theta": _closed(0, 1, "a trace decay"),
    "gamma": _closed(0, 1, "a discount"),
    "clip_epsilon": Range(0, 1, "a clip around the ratio 1", low_open=True, high_open=True),
    "ppo_epochs": _closed(1, 1000, "at most 1000 passes per step"),
    "epsilon": _closed(0, 1, "a probability"),
    "fourier_order": _closed(1, 12, "at most 13^2 = 169 features"),
    "init_weight": _closed(-1e6, 1e6, "a weight on the returns' scale (at most 1e3 a run)"),
    "critic_alpha": _above(0, 1000, "a step size; far below 1000 every run diverges"),
}
_set_ranges(AgentParams, AGENT_RANGES)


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
    start_x: float = _p(
        0.0,
        "m",
        "project default (paper §3.1 gives no start; at rest at the bottom end)",
        "the first episode of a run starts at rest here",
    )

    def __post_init__(self) -> None:
        _check_choices(self)  # every field's type, finiteness and range (SCHEME_RANGES)
        if self.test_every % 2:
            raise ParameterError(
                f"test_every must be even (tests are training episodes), got {self.test_every}"
            )

    def replace(self, **changes: Any) -> SchemeParams:
        return dataclasses.replace(self, **changes)

    @property
    def test_episodes(self) -> tuple[int, ...]:
        return tuple(range(0, self.n_episodes, self.test_every))

    def episode_kind(self, episode: int) -> str:
        if episode % 2:
            return "explore"
        return "test" if episode % self.test_every == 0 else "train"


#: The range of every numeric field of :class:`SchemeParams`.
SCHEME_RANGES: dict[str, Range] = {
    "n_episodes": _closed(1, 10**9, "at most 1e9 episodes per run"),
    "train_steps": _closed(1, 1_000_000, "at most 1e6 steps per episode (14 h at 20 Hz)"),
    "explore_steps": _closed(1, 1_000_000, "at most 1e6 steps per episode (14 h at 20 Hz)"),
    "test_every": _closed(2, 1_000_000, "an even number of episodes"),
    "explore_half_size": _closed(1, 1000, "a part of the action set, at most n_actions"),
    "safety_distance": _closed(0, 100, "a zone at most as long as the track"),
    "safety_velocity": _closed(0, 100, "a speed of at most 100 m/s"),
    "replay_episodes": _closed(1, 1000, "a buffer of at most 1000 episodes"),
    "replay_draws": _closed(1, 10_000, "at most 1e4 replayed samples per step"),
    "start_x": _closed(0, 100, "a place on the track, at most track_length"),
}
_set_ranges(SchemeParams, SCHEME_RANGES)


def check_together(scheme: SchemeParams, rig: RigProfile) -> None:
    """What a run needs of its scheme and its rig together: the first episode starts on the
    track, and an exploration half is part of the action set (paper §3.1)."""
    if not 0.0 <= scheme.start_x <= rig.track_length:
        raise ParameterError(
            f"start_x must lie on the track [0, track_length = {_number(rig.track_length)}] m, "
            f"got {scheme.start_x!r}"
        )
    if scheme.explore_half_size > rig.n_actions:
        raise ParameterError(
            f"explore_half_size must be at most n_actions = {rig.n_actions} actions, got "
            f"{scheme.explore_half_size!r}"
        )


#: the largest integer parameter accepted: the compiled kernels take 64-bit integers
_INT_LIMIT = 2**53


def _check_finite(obj: Any) -> None:
    """Every field of its default's type (a float field takes an integer too), every float
    finite, every int within 64-bit range, and every numeric field inside its physical
    :class:`Range`: an ``inf`` or ``nan`` that passes ``> 0`` checks would
    otherwise reach the kernels and yield NaNs, and a value outside its range divides by zero
    or makes a step endless (2^63 force samples)."""
    for f in fields(obj):
        value = getattr(obj, f.name)
        kind: type = type(f.default)
        if kind is bool:
            if not isinstance(value, bool):
                raise ParameterError(f"{f.name} must be true or false, got {value!r}")
            continue
        if kind is str:
            if not isinstance(value, str):
                raise ParameterError(f"{f.name} must be a name (text), got {value!r}")
            continue
        # a --set value or a caller's may be of another type: numpy's numbers are numbers too
        integral = isinstance(value, numbers.Integral) and not isinstance(value, bool)
        if kind is int and not integral:
            raise ParameterError(f"{f.name} must be an integer, got {value!r}")
        real = isinstance(value, numbers.Real) and not isinstance(value, bool)
        if kind is float and not real:
            raise ParameterError(f"{f.name} must be a number, got {value!r}")
        if not real:  # a field of no number type (none today)
            continue
        if not integral and not math.isfinite(value):
            raise ParameterError(f"{f.name} must be a finite number, got {value!r}")
        bounds = f.metadata.get("range")
        if bounds is not None and not bounds.contains(value):
            unit = f.metadata.get("unit", "-")
            unit = "" if unit == "-" else f" {unit}"
            raise ParameterError(
                f"{f.name} must be in {bounds.interval()}{unit} ({bounds.why}), got {value!r}"
            )
        if integral and abs(value) > _INT_LIMIT:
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
    """Rows of (name, default, unit, range, range_why, source, doc) for a parameter dataclass;
    ``range`` is the interval (``(0, 10]``) of a numeric field and ``range_why`` its reason, the
    choices of a named option, or true / false."""
    rows = []
    for f in fields(cls):
        bounds = f.metadata.get("range")
        choices = f.metadata.get("choices")
        why = ""
        if bounds is not None:
            allowed, why = bounds.interval(), bounds.why
        elif choices is not None:
            allowed = " / ".join(map(str, choices))
        elif isinstance(f.default, bool):
            allowed = "true / false"
        else:
            allowed = ""
        rows.append(
            {
                "name": f.name,
                "default": f.default,
                "unit": f.metadata.get("unit", ""),
                "range": allowed,
                "range_why": why,
                "source": f.metadata.get("source", ""),
                "doc": f.metadata.get("doc", ""),
            }
        )
    return rows
