"""``identify_profile``: a rig profile from a run's step logs alone (no load cell, no sweep).

What it fits, on the model the base profile names:

* the thrust curve a(m) = a_max (1 - exp(-m / tau)) and the incline's gravity G (eq. 10-11);
* on the realistic model: the actuation latency (0 or 1 steps; the delay the data show beyond
  the sensor chain's own), the wires' push and zone near the ends (paper §4.1) and the IR
  sensor's output noise;
* under ``track_ends = bounce``: the ends' restitution (``rig_restitution`` on the realistic
  model, ``restitution`` on the ideal one).

Everything else (the track, the mass, the sensor curve and chain timing, the thrust and wire
noise) comes from the base profile unchanged. docs/identify.md says how, and how well.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from airsled.identify.data import (
    WINDOW_STEPS,
    Episode,
    IdentifyError,
    Structure,
    Windows,
    as_columns,
    lead_steps,
    make_windows,
    split_episodes,
)
from airsled.identify.fit import DynamicsFit, at_bound, fit_dynamics, fitted_names, physics_of
from airsled.identify.uncertainty import (
    bootstrap,
    episode_blocks,
    interval,
    resample_counts,
)
from airsled.params import RigProfile

__all__ = ["Estimate", "IdentifiedProfile", "identify_profile", "PROFILE_FIELD", "RESOLUTION"]

#: the profile field each fitted value is written to (the restitution's depends on the model)
PROFILE_FIELD = {
    "thrust_a_max": "thrust_a_max",
    "thrust_tau": "thrust_tau",
    "gravity": "gravity",
    "wire_accel": "wire_accel",
    "wire_zone": "wire_zone",
    "sensor_noise_std": "sensor_noise_std",
}
#: a value counts as identified when its standard error is at most the larger of a share of
#: the value and a floor in its own unit (a share alone would never accept "no wires")
RESOLUTION: dict[str, tuple[float, float]] = {
    "thrust_a_max": (0.10, 0.0),
    "thrust_tau": (0.10, 0.0),
    "gravity": (0.10, 0.0),
    "wire_accel": (0.10, 0.02),
    "wire_zone": (0.10, 0.02),
    "restitution": (0.10, 0.05),
    "sensor_noise_std": (0.25, 0.001),
}
#: what a value is called in messages
LABEL = {
    "thrust_a_max": "the thrust curve's a_max",
    "thrust_tau": "the thrust curve's tau",
    "gravity": "the incline's gravity",
    "wire_accel": "the wires' push",
    "wire_zone": "the wires' zone",
    "restitution": "the ends' restitution",
    "sensor_noise_std": "the sensor noise",
    "latency_steps": "the latency",
}
UNIT = {
    "thrust_a_max": "m/s^2",
    "thrust_tau": "motor units",
    "gravity": "m/s^2",
    "wire_accel": "m/s^2",
    "wire_zone": "m",
    "restitution": "-",
    "sensor_noise_std": "V",
    "latency_steps": "steps",
}
#: the latency's confidence: the share of bootstrap resamples that prefer the chosen one
LATENCY_SHARE_MIN = 0.95


@dataclass
class Estimate:
    """One identified value with its 95 % bootstrap interval and standard error.

    ``held``: not fitted, kept at the base profile's value (asked for, or with ``short_data =
    "hold"`` because the logs could not tell it). ``field``: the profile field it goes to.
    """

    name: str
    field: str
    value: float
    low: float
    high: float
    se: float
    base: float
    unit: str
    held: bool = False
    note: str = ""

    def to_dict(self) -> dict[str, Any]:
        return {k: _plain(v) for k, v in self.__dict__.items()}


@dataclass
class IdentifiedProfile:
    """What :func:`identify_profile` found: the profile, each value with its interval, and how
    the fit went (``diagnostics``). ``fit``, ``windows``, ``episodes`` are kept for the report."""

    profile: RigProfile
    estimates: dict[str, Estimate]
    diagnostics: dict[str, Any]
    fit: DynamicsFit = field(repr=False)
    windows: Windows = field(repr=False)
    episodes: list[Episode] = field(repr=False)
    structure: Structure = field(repr=False)
    bootstrap_values: dict[str, np.ndarray] = field(default_factory=dict, repr=False)

    def to_dict(self) -> dict[str, Any]:
        return {
            "estimates": {k: e.to_dict() for k, e in self.estimates.items()},
            "diagnostics": {k: _plain(v) for k, v in self.diagnostics.items()},
        }


def _plain(v: Any) -> Any:
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, dict):
        return {k: _plain(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_plain(x) for x in v]
    return v


def _needed(n_episodes: int, se: float, limit: float) -> str:
    if not math.isfinite(se) or limit <= 0:
        return "more episodes that reach it"
    need = max(n_episodes + 1, math.ceil(n_episodes * (se / limit) ** 2))
    return f"about {need} episodes"


def identify_profile(
    transitions: Any,
    base_profile: RigProfile,
    *,
    fix: tuple[str, ...] | list[str] = (),
    latency: int | None = None,
    n_boot: int = 2000,
    seed: int = 0,
    short_data: str = "error",
) -> IdentifiedProfile:
    """Fit a rig profile to the transitions of a run (one row per step; see docs/identify.md).

    ``transitions``: a pyarrow Table, pandas DataFrame or mapping of columns with at least
    ``episode, step, action, x, x_next`` (``algo, variant, seed`` keep runs apart; ``kind`` and
    ``true_x_next`` are reported when present). ``base_profile``: the model to fit (its
    ``model``: ideal or realistic) and every value not fitted; the fit starts from its values.
    ``fix``: values to keep at the base profile's (names as in :data:`RESOLUTION`, or
    ``latency_steps``). ``latency``: take this latency instead of choosing it. ``n_boot``:
    bootstrap resamples of the episodes for the intervals (0: normal intervals from the
    standard errors; see :mod:`airsled.identify.uncertainty`). ``short_data``: ``"error"`` raises
    :class:`IdentifyError` when the logs cannot tell a value; ``"hold"`` keeps such values at
    the base profile's and says so in their note.
    """
    t0 = time.perf_counter()
    if short_data not in ("error", "hold"):
        raise ValueError(f"short_data must be 'error' or 'hold', got {short_data!r}")
    episodes_all = split_episodes(as_columns(transitions))
    structure = Structure.from_profile(base_profile)
    lead = lead_steps(structure)
    min_steps = lead + WINDOW_STEPS + 1
    episodes = [ep for ep in episodes_all if len(ep) >= min_steps]
    if not episodes:
        raise IdentifyError(
            f"the step log's {len(episodes_all)} episode(s) are all shorter than {min_steps} "
            "steps; at least one longer episode is needed (the paper's are 200 and 400)"
        )
    windows = make_windows(episodes, lead)
    names = fitted_names(structure)
    unknown = [n for n in fix if n not in RESOLUTION and n != "latency_steps"]
    if unknown:
        known = ", ".join([*RESOLUTION, "latency_steps"])
        raise IdentifyError(f"cannot fix {unknown[0]!r}: the fitted values are {known}")
    free = [n for n in names if n not in fix]
    start = physics_of(base_profile)
    rng = np.random.default_rng(seed)
    counts = resample_counts(len(episodes), n_boot, rng) if n_boot > 0 else None

    # The latency: both candidates are fitted, the lower cost wins (realistic model only).
    if not structure.realistic:
        candidates = [0]
    elif latency is not None:
        candidates = [int(latency)]
    elif "latency_steps" in fix:
        candidates = [base_profile.latency_steps]
    else:
        candidates = [start.latency, 1 - start.latency]
    fits: dict[int, DynamicsFit] = {}
    for lat in candidates:  # each from the base profile's values
        fits[lat] = fit_dynamics(
            windows, structure, base_profile, replace(start, latency=lat), free, lead
        )
    if len(candidates) == 2:  # and each again from the other's: the better one stays
        found = {lat: f.physics for lat, f in fits.items()}
        for lat in candidates:
            other = found[1 - lat]
            again = fit_dynamics(
                windows, structure, base_profile, replace(other, latency=lat), free, lead
            )
            if again.cost < fits[lat].cost:
                fits[lat] = again
    best = min(fits, key=lambda lat: fits[lat].cost)
    fit = fits[best]
    bad = at_bound(fit, structure)
    if bad:
        raise IdentifyError(
            f"the fit did not converge to a physical value: {LABEL[bad[0]]} ran to the edge of "
            f"its range ({getattr(fit.physics, bad[0]):.4g} {UNIT[bad[0]]}); check that the "
            "log is of this rig and that the base profile's model and sensor curve match it"
        )

    def estimates_of(fit: DynamicsFit, free: list[str]) -> Any:
        replicates = None
        if counts is not None:
            values = np.array([getattr(fit.physics, n) for n in free])
            replicates = bootstrap(values, episode_blocks(fit, windows), counts)
        return _estimates(fit, windows, structure, base_profile, free, replicates, len(episodes))

    estimates, boot_values = estimates_of(fit, free)
    short = [e for e in estimates.values() if e.note.startswith("not identified")]
    if short and short_data == "error":
        e = short[0]
        more = f" (and {len(short) - 1} more)" if len(short) > 1 else ""
        raise IdentifyError(
            f"the logs are too short to identify {e.note[len('not identified: ') :]}{more}"
        )
    if short:  # hold them at the base profile's values and fit the rest again
        held = [e.name for e in short]
        free = [n for n in free if n not in held]
        fit = fit_dynamics(
            windows, structure, base_profile, replace(fit.physics, latency=best), free, lead
        )
        notes = {e.name: e.note for e in short}
        estimates, boot_values = estimates_of(fit, free)
        for name, note in notes.items():
            estimates[name].held = True
            estimates[name].note = note + "; held at the base profile's value"

    latency_est, share = _latency_estimate(fits, best, windows, counts, base_profile, structure)
    if latency_est is not None:
        estimates["latency_steps"] = latency_est
        if (
            share is not None
            and share < LATENCY_SHARE_MIN
            and "latency_steps" not in fix
            and latency is None
        ):
            latency_est.note = (
                f"not identified: {share:.0%} of the resamples prefer latency {best}, fewer than "
                f"{LATENCY_SHARE_MIN:.0%}"
            )
            if short_data == "error":
                raise IdentifyError(
                    f"the logs are too short to identify the latency: {share:.0%} of the "
                    f"bootstrap resamples prefer {best} step(s) (at least {LATENCY_SHARE_MIN:.0%} "
                    "are needed); log more episodes, or pass --fix latency_steps"
                )

    noise = None
    if structure.realistic and "sensor_noise_std" not in fix:
        from airsled.identify.noise import fit_sensor_noise

        noise = fit_sensor_noise(episodes, windows, fit, base_profile, lead, seed=seed)
        estimates["sensor_noise_std"] = _noise_estimate(
            noise, base_profile, counts, len(episodes), short_data
        )
        if counts is not None:
            boot_values["sensor_noise_std"] = np.array([noise.solve(c) for c in counts])

    changes: dict[str, Any] = {}
    for e in estimates.values():
        if not e.held:
            changes[e.field] = int(e.value) if e.field == "latency_steps" else float(e.value)
    profile = base_profile.replace(**changes)
    n_meas = windows.measured.size
    diagnostics = {
        "model": base_profile.model,
        "track_ends": base_profile.track_ends,
        "episodes": len(episodes),
        "episodes_skipped": len(episodes_all) - len(episodes),
        "steps": int(sum(len(ep) for ep in episodes)),
        "windows": windows.n,
        "window_steps": WINDOW_STEPS,
        "measurements_fitted": n_meas,
        "chain_delay_s": structure.delay,
        "chain_delay_jitter_s": structure.delay_jitter,
        "cost_by_latency": {str(k): f.cost for k, f in fits.items()},
        "latency_share": share,
        "residual_rms_mm": float(1e3 * np.sqrt(np.mean(fit.raw**2))),
        "residual_median_abs_mm": float(1e3 * np.median(np.abs(fit.raw))),
        "function_evaluations": int(sum(f.nfev for f in fits.values())),
        "bootstrap_resamples": int(n_boot),
        "seconds": time.perf_counter() - t0,
    }
    return IdentifiedProfile(
        profile=profile,
        estimates=estimates,
        diagnostics=diagnostics,
        fit=fit,
        windows=windows,
        episodes=episodes,
        structure=structure,
        bootstrap_values=boot_values,
    )


def _field(name: str, profile: RigProfile) -> str:
    if name == "restitution":
        return "rig_restitution" if profile.model == "realistic" else "restitution"
    return PROFILE_FIELD[name]


def _estimates(
    fit: DynamicsFit,
    windows: Windows,
    structure: Structure,
    base: RigProfile,
    free: list[str],
    boot: np.ndarray | None,
    n_episodes: int,
) -> tuple[dict[str, Estimate], dict[str, np.ndarray]]:
    blocks = episode_blocks(fit, windows)
    se = blocks.standard_errors()
    info = np.diag(blocks.S.sum(axis=0))
    values = np.array([getattr(fit.physics, n) for n in free])
    out: dict[str, Estimate] = {}
    boot_values: dict[str, np.ndarray] = {}
    base_phys = physics_of(base)
    for name in fitted_names(structure):
        fld = _field(name, base)
        if name not in free:
            v = float(getattr(base_phys, name))
            out[name] = Estimate(name, fld, v, v, v, 0.0, v, UNIT[name], held=True, note="held")
            continue
        i = free.index(name)
        v = float(values[i])
        s = float(se[i]) if info[i] > 0 else math.inf
        if (
            boot is not None
            and math.isfinite(s)
            and np.isfinite(boot[:, i]).sum() >= 0.9 * len(boot)
        ):
            lo, hi, s_boot = interval(v, boot[:, i], n_episodes)
            s = max(s, s_boot)
            boot_values[name] = boot[:, i]
        else:
            lo, hi = v - 1.96 * s, v + 1.96 * s
        lo_b, hi_b = _bounds(name, structure)
        est = Estimate(
            name,
            fld,
            v,
            float(max(lo, lo_b)),
            float(min(hi, hi_b)),
            s,
            float(getattr(base_phys, name)),
            UNIT[name],
        )
        share, floor = RESOLUTION[name]
        limit = max(share * abs(v), floor)
        if not s <= limit:
            what = (
                f"{LABEL[name]} ({n_episodes} episode(s) give a standard error of {s:.3g} "
                f"{UNIT[name]}, above {limit:.3g}; {_needed(n_episodes, s, limit)} are needed, "
                f"or pass --fix {name} to keep the base profile's {est.base:.4g})"
                if math.isfinite(s)
                else f"{LABEL[name]} (nothing in {n_episodes} episode(s) depends on it: "
                f"{_why_none(name)}; log more episodes, or pass --fix {name})"
            )
            est.note = "not identified: " + what
        out[name] = est
    return out, boot_values


def _why_none(name: str) -> str:
    if name == "restitution":
        return "the sled never hit an end"
    if name in ("wire_accel", "wire_zone"):
        return "the sled never entered the wires' zones"
    return "the motor values logged do not vary"


def _bounds(name: str, structure: Structure) -> tuple[float, float]:
    from airsled.identify.fit import BOUNDS

    lo, hi = BOUNDS[name]
    if name == "wire_zone":
        hi = structure.track_length / 2
    return lo, hi


def _latency_estimate(
    fits: dict[int, DynamicsFit],
    best: int,
    windows: Windows,
    counts: np.ndarray | None,
    base: RigProfile,
    structure: Structure,
) -> tuple[Estimate | None, float | None]:
    if not structure.realistic:
        return None, None
    value = float(best)
    if len(fits) < 2:
        note = "held" if best == base.latency_steps else "given"
        return (
            Estimate(
                "latency_steps", "latency_steps", value, value, value, 0.0,
                float(base.latency_steps), UNIT["latency_steps"], held=note == "held", note=note,
            ),
            None,
        )  # fmt: skip
    other = next(k for k in fits if k != best)
    e_count = windows.n_episodes
    gain = fits[other].episode_costs(e_count) - fits[best].episode_costs(e_count)
    if counts is None:
        counts = np.ones((1, e_count))
    share = float(np.mean(counts @ gain > 0))
    prefer = [best] + ([other] if share < 0.975 else [])
    return (
        Estimate(
            "latency_steps",
            "latency_steps",
            value,
            float(min(prefer)),
            float(max(prefer)),
            0.0,
            float(base.latency_steps),
            UNIT["latency_steps"],
            note=f"{share:.1%} of the bootstrap resamples prefer it",
        ),
        share,
    )


def _noise_estimate(
    noise: Any, base: RigProfile, counts: np.ndarray | None, n_episodes: int, short_data: str
) -> Estimate:
    name = "sensor_noise_std"
    v = float(noise.value)
    if counts is not None:
        lo, hi, s = interval(v, np.array([noise.solve(c) for c in counts]), n_episodes)
        lo = max(lo, 0.0)
    else:
        lo = hi = v
        s = math.nan
    est = Estimate(name, name, v, float(lo), float(hi), s, float(base.sensor_noise_std), UNIT[name])
    share, floor = RESOLUTION[name]
    limit = max(share * abs(v), floor)
    if math.isfinite(s) and s > limit:
        est.note = (
            f"not identified: {LABEL[name]} ({n_episodes} episode(s) give a standard error of "
            f"{s:.3g} V, above {limit:.3g}; {_needed(n_episodes, s, limit)} are needed, or "
            f"pass --fix {name})"
        )
        if short_data == "error":
            raise IdentifyError("the logs are too short to identify " + est.note[16:])
        est.held = True
        est.value = est.base
    return est
