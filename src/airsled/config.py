"""Run configuration: the flags of ``airsled train`` plus every parameter, read from and written
to TOML with strict checking (unknown keys and wrong types are errors, never ignored).

A file looks like this (every key optional; values shown are the defaults)::

    algo = ["a2c"]            # or "a2c"; a learner of airsled.learners.registry (a2c,
                              # a2c-lambda, ppo, sarsa-lambda) or "all" (the paper's three)
    variant = ["base"]        # base, offpac, er, or "all"
    selection = "stochastic"  # or "deterministic"
    seeds = "0-9"             # "0-9", "0,3,7" or a list of integers
    episodes = 101
    model = "ideal"           # or "realistic"
    alpha = 0.01

    [agent]                   # AgentParams (Table 1)
    [scheme]                  # SchemeParams (Algorithm 1)
    [rig]                     # RigProfile (the physical rig)
    [learner.sarsa-lambda]    # a learner's own parameters (its registry entry's params class)
"""

from __future__ import annotations

import dataclasses
import os
import re
import tomllib
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import tomli_w

# the atomic writes live in airsled.io; they are kept importable from here for earlier callers
from airsled.io import atomic_write_bytes, atomic_write_text
from airsled.learners import registry
from airsled.params import (
    ALGORITHMS,
    MODELS,
    SELECTIONS,
    VARIANTS,
    AgentParams,
    ParameterError,
    RigProfile,
    SchemeParams,
    check_together,
)

__all__ = [
    "ConfigError",
    "RunConfig",
    "parse_seeds",
    "parse_choices",
    "check_jobs",
    "load_config",
    "save_config",
    "params_from_dict",
    "params_to_dict",
    "load_profile",
    "save_profile",
    "atomic_write_bytes",
    "atomic_write_text",
    "profile_warnings",
]

LOOPS = ("compiled", "python")


class ConfigError(ValueError):
    """A configuration value or file is wrong; the message names it and says how to fix it."""


@dataclass(frozen=True)
class RunConfig:
    """Everything needed to rerun ``airsled train``."""

    algos: tuple[str, ...] = ("a2c",)
    variants: tuple[str, ...] = ("base",)
    selection: str = "stochastic"
    seeds: tuple[int, ...] = tuple(range(10))
    agent: AgentParams = field(default_factory=AgentParams)
    scheme: SchemeParams = field(default_factory=SchemeParams)
    rig: RigProfile = field(default_factory=RigProfile)
    loop: str = "compiled"
    #: (learner name, its own parameters) for learners whose registry entry has a params class
    learner: tuple[tuple[str, Any], ...] = ()

    def __post_init__(self) -> None:
        for name, values, allowed in (
            ("algo", self.algos, registry.learner_names()),
            ("variant", self.variants, registry.variant_names()),
        ):
            if not values:
                raise ConfigError(f"at least one {name} is needed")
            for v in values:
                if v not in allowed:
                    raise ConfigError(
                        f"unknown {name} {v!r}; choose from {', '.join(allowed)} or 'all'"
                    )
        if self.selection not in SELECTIONS:
            raise ConfigError(
                f"unknown selection {self.selection!r}; choose from {', '.join(SELECTIONS)}"
            )
        for algo in self.algos:
            for variant in self.variants:
                try:
                    registry.check_learner(algo, variant, self.selection)
                except registry.RegistryError as exc:
                    raise ConfigError(str(exc)) from None
        if self.loop not in LOOPS:
            raise ConfigError(f"unknown loop {self.loop!r}; choose from {', '.join(LOOPS)}")
        if not self.seeds:
            raise ConfigError("at least one seed is needed")
        if len(set(self.seeds)) != len(self.seeds):
            raise ConfigError(f"seeds repeat: {list(self.seeds)}")
        try:  # a field's own range is its dataclass's; these are the scheme's and the rig's
            check_together(self.scheme, self.rig)
        except ParameterError as exc:
            raise ConfigError(f"[scheme] {exc}") from None

    def learner_params(self, algo: str) -> Any:
        """``algo``'s own parameters: those given, else its params class's defaults (None for
        a learner that has none, such as the actor-critics, which read ``agent``)."""
        given = dict(self.learner)
        if algo in given:
            return given[algo]
        cls = registry.learner_params(algo)
        return cls() if cls is not None else None

    def to_dict(self) -> dict[str, Any]:
        return {
            "algo": list(self.algos),
            "variant": list(self.variants),
            "selection": self.selection,
            "seeds": list(self.seeds),
            "loop": self.loop,
            "agent": params_to_dict(self.agent),
            "scheme": params_to_dict(self.scheme),
            "rig": params_to_dict(self.rig),
            **self._learner_dict(),
        }

    def _learner_dict(self) -> dict[str, Any]:
        tables = {}
        for algo in self.algos:
            own = self.learner_params(algo)
            if own is not None:
                tables[algo] = params_to_dict(own)
        return {"learner": tables} if tables else {}


# ------------------------------------------------------------------------------ parsing
_RANGE = re.compile(r"^\s*([0-9]+)\s*-\s*([0-9]+)\s*$")
#: Seeds are 0 <= seed <= MAX_SEED (they go into int64 columns) and a list holds at most
#: MAX_SEEDS of them; ``airsled train`` estimates the size of a grid before it starts.
MAX_SEED = 2**63 - 1
MAX_SEEDS = 1_000_000


def parse_seeds(text: str | int | list[int] | tuple[int, ...]) -> tuple[int, ...]:
    """``"0-9"`` → 0..9, ``"0,3,7"`` → (0, 3, 7); a list of ints passes through checked."""
    if isinstance(text, bool):
        raise ConfigError(f"seeds must be like '0-9' or '0,3,7', got {text!r}")
    if isinstance(text, int):
        text = [text]
    if isinstance(text, list | tuple):
        if not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in text):
            raise ConfigError(f"seeds must be non-negative integers, got {list(text)!r}")
        if len(text) > MAX_SEEDS:
            raise ConfigError(f"at most {MAX_SEEDS:,} seeds, got {len(text):,}")
        seeds = tuple(text)
    else:
        seeds_list: list[int] = []
        for part in str(text).split(","):
            part = part.strip()
            m = _RANGE.match(part)
            if m:
                lo, hi = int(m.group(1)), int(m.group(2))
                if hi < lo:
                    raise ConfigError(f"seed range {part!r} runs backwards; write it as {hi}-{lo}")
                if hi - lo + 1 + len(seeds_list) > MAX_SEEDS:
                    raise ConfigError(
                        f"seed range {part!r} has {hi - lo + 1:,} seeds; at most {MAX_SEEDS:,}"
                    )
                seeds_list.extend(range(lo, hi + 1))
            elif part.isascii() and part.isdigit():
                seeds_list.append(int(part))
            else:
                raise ConfigError(
                    f"malformed seed list {text!r}: {part!r} is not a number or a range like 0-9"
                )
        seeds = tuple(seeds_list)
    if not seeds:
        raise ConfigError("the seed list is empty")
    if max(seeds) > MAX_SEED:
        raise ConfigError(f"seeds must be at most {MAX_SEED} (2^63 - 1), got {max(seeds)}")
    if len(set(seeds)) != len(seeds):
        raise ConfigError(f"seeds repeat in {text!r}")
    return seeds


def check_jobs(jobs: int) -> int:
    """``--jobs N`` of every command: N parallel runs, 0 for all cores; returns N."""
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 0:
        raise ConfigError(f"--jobs must be >= 0 (0 = all cores), got {jobs}")
    return jobs


def parse_choices(
    values: str | list[str] | tuple[str, ...],
    allowed: tuple[str, ...],
    name: str,
    everything: tuple[str, ...] | None = None,
) -> tuple[str, ...]:
    """Repeatable choice flags: each value may be comma-separated; 'all' selects every one of
    ``everything`` (default: ``allowed``)."""
    if isinstance(values, str):
        values = [values]
    out: list[str] = []
    for value in values:
        if not isinstance(value, str):
            raise ConfigError(f"{name} must be a string or a list of strings, got {value!r}")
        for item in value.split(","):
            item = item.strip()
            if item == "all":
                out.extend(a for a in (everything or allowed) if a not in out)
            elif item in allowed:
                if item not in out:
                    out.append(item)
            else:
                raise ConfigError(
                    f"unknown {name} {item!r}; choose from {', '.join(allowed)} or all"
                )
    if not out:
        raise ConfigError(f"no {name} given")
    return tuple(out)


def _expected_type(default: Any) -> tuple[type, ...]:
    if isinstance(default, bool):
        return (bool,)
    if isinstance(default, int):
        return (int,)
    if isinstance(default, float):
        return (float, int)
    if isinstance(default, str):
        return (str,)
    raise TypeError(default)


def params_from_dict(cls: type, values: dict[str, Any], section: str) -> Any:
    """Build a parameter dataclass from a TOML table, rejecting unknown keys and wrong types."""
    if not isinstance(values, dict):
        raise ConfigError(f"[{section}] must be a table of parameters")
    known = {f.name: f for f in fields(cls)}
    kwargs: dict[str, Any] = {}
    for key, value in values.items():
        if key not in known:
            close = [k for k in known if k.startswith(key[:4])] or sorted(known)[:6]
            raise ConfigError(
                f"unknown key {key!r} in [{section}]; known keys include: {', '.join(close)}"
            )
        types = _expected_type(known[key].default)
        if isinstance(value, bool) and bool not in types or not isinstance(value, types):
            raise ConfigError(
                f"[{section}] {key} must be {types[0].__name__}, got {type(value).__name__} "
                f"{value!r}"
            )
        kwargs[key] = float(value) if types[0] is float else value
    try:
        return cls(**kwargs)
    except ParameterError as exc:
        raise ConfigError(f"[{section}] {exc}") from None


def params_to_dict(obj: Any) -> dict[str, Any]:
    return {f.name: getattr(obj, f.name) for f in fields(obj)}


_TOP_KEYS = {
    "algo",
    "variant",
    "selection",
    "seeds",
    "episodes",
    "model",
    "alpha",
    "loop",
    "agent",
    "scheme",
    "rig",
    "learner",
    "airsled_version",
    "command",
    "rig_quality",  # a rig run's missing and over-run steps (hardware.serial_rig); not a setting
}


def config_from_dict(data: dict[str, Any], source: str = "config") -> RunConfig:
    """A RunConfig from the parsed contents of a config file."""
    unknown = set(data) - _TOP_KEYS
    if unknown:
        raise ConfigError(
            f"{source}: unknown key {sorted(unknown)[0]!r}; top-level keys are "
            f"{', '.join(sorted(_TOP_KEYS - {'airsled_version', 'command', 'rig_quality'}))}"
        )
    try:
        agent = params_from_dict(AgentParams, data.get("agent", {}), "agent")
        scheme = params_from_dict(SchemeParams, data.get("scheme", {}), "scheme")
        rig = params_from_dict(RigProfile, data.get("rig", {}), "rig")
        if "alpha" in data:
            agent = _replace(agent, "agent", alpha=_number(data["alpha"], "alpha"))
        if "episodes" in data:
            scheme = _replace(scheme, "scheme", n_episodes=_integer(data["episodes"], "episodes"))
        if "model" in data:
            if data["model"] not in MODELS:
                raise ConfigError(
                    f"unknown model {data['model']!r}; choose from {', '.join(MODELS)}"
                )
            rig = _replace(rig, "rig", model=data["model"])
        kw: dict[str, Any] = {"agent": agent, "scheme": scheme, "rig": rig}
        if "algo" in data:
            kw["algos"] = parse_choices(data["algo"], registry.learner_names(), "algo", ALGORITHMS)
        if "variant" in data:
            kw["variants"] = parse_choices(
                data["variant"], registry.variant_names(), "variant", VARIANTS
            )
        if "learner" in data:
            kw["learner"] = _learner_tables(data["learner"])
        if "selection" in data:
            kw["selection"] = data["selection"]
        if "seeds" in data:
            kw["seeds"] = parse_seeds(data["seeds"])
        if "loop" in data:
            kw["loop"] = data["loop"]
        return RunConfig(**kw)
    except ConfigError as exc:
        raise ConfigError(f"{source}: {exc}") from None


def _learner_tables(tables: Any) -> tuple[tuple[str, Any], ...]:
    """``[learner.NAME]`` tables: each learner's own parameters, checked by its params class."""
    if not isinstance(tables, dict):
        raise ConfigError("[learner] must hold one table per learner, e.g. [learner.sarsa-lambda]")
    out = []
    for name, values in tables.items():
        try:
            cls = registry.learner_params(name)
        except registry.RegistryError as exc:
            raise ConfigError(f"[learner.{name}]: {exc}") from None
        if cls is None:
            raise ConfigError(
                f"[learner.{name}]: {name} has no parameters of its own; set them in [agent]"
            )
        out.append((name, params_from_dict(cls, values, f"learner.{name}")))
    return tuple(out)


def _number(value: Any, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(f"{name} must be a number, got {value!r}")
    return float(value)


def _integer(value: Any, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ConfigError(f"{name} must be an integer, got {value!r}")
    return value


def _replace(obj: Any, section: str, **changes: Any) -> Any:
    try:
        return dataclasses.replace(obj, **changes)
    except ParameterError as exc:
        raise ConfigError(str(exc)) from None


def _read_toml(path: str | os.PathLike[str]) -> dict[str, Any]:
    path = Path(path)
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such file") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML ({exc})") from None
    except UnicodeDecodeError:
        raise ConfigError(f"{path}: not valid TOML (not UTF-8 text)") from None
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read ({exc.strerror})") from None


def load_config(path: str | os.PathLike[str]) -> RunConfig:
    return config_from_dict(_read_toml(path), str(path))


def save_config(config: RunConfig, path: str | os.PathLike[str], **extra: Any) -> None:
    """Write ``config`` (plus extra top-level keys such as the package version) atomically."""
    data = {**extra, **config.to_dict()}
    atomic_write_text(path, tomli_w.dumps(data))


def load_profile(path: str | os.PathLike[str]) -> RigProfile:
    """A rig profile file: a TOML file whose [rig] table holds RigProfile fields."""
    data = _read_toml(path)
    extra = set(data) - {"rig", "units", "source", "airsled_version"}
    if extra:
        raise ConfigError(f"{path}: unknown key {sorted(extra)[0]!r}; a profile has a [rig] table")
    try:
        return params_from_dict(RigProfile, data.get("rig", {}), "rig")
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None


def profile_warnings(profile: RigProfile) -> list[str]:
    """Settings that are valid but cannot work, as warnings (one line each)."""
    warnings = []
    top = profile.thrust(profile.motor_max)
    if top <= profile.gravity:
        warnings.append(
            f"the largest thrust, a({profile.motor_max:g}) = {top:.3g} m/s^2 (thrust_a_max "
            f"{profile.thrust_a_max:g}), is not above gravity {profile.gravity:g} m/s^2: no motor "
            "value can hold the sled on the incline; check thrust_a_max and thrust_tau"
        )
    return warnings


def save_profile(profile: RigProfile, path: str | os.PathLike[str], source: str = "") -> None:
    """Write a rig profile with a [units] table naming each field's unit."""
    units = {f.name: f.metadata.get("unit", "") for f in fields(RigProfile)}
    data: dict[str, Any] = {"rig": params_to_dict(profile), "units": units}
    if source:
        data["source"] = source
    atomic_write_text(path, tomli_w.dumps(data))
