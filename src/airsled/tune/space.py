"""The search space of ``airsled tune``: a TOML file of parameter ranges, strictly checked.

A space is one table per parameter, named as an ``[agent]`` or ``[scheme]`` field of
``airsled params`` or ``selection``::

    [alpha]
    low = 3e-4
    high = 0.1
    log = true          # optional: a log-uniform range

    [fourier_order]     # an integer parameter gives an integer range
    low = 2
    high = 7
    step = 1            # optional (integers only)

    [selection]
    choices = ["stochastic", "deterministic"]

The default (``airsled/data/tune-space.toml``, docs/tuning.md) is trimmed to the parameters that
can change the runs of a study; a file given with ``--space`` is used as written. Every
endpoint and choice is checked against the parameter's own domain before anything runs, so a
trial never fails on a value the space allowed. Optuna is imported only by :meth:`Space.suggest`.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, fields
from importlib import resources
from pathlib import Path
from typing import Any

from airsled.config import RunConfig
from airsled.params import SELECTIONS, AgentParams, ParameterError, SchemeParams

__all__ = ["SpaceError", "Dimension", "Space", "load_space", "default_space", "DEFAULT_SPACE"]

DEFAULT_SPACE = "tune-space.toml"

#: Scheme fields that define the measurement itself (episodes, test schedule), never tuned.
FIXED_SCHEME = ("n_episodes", "train_steps", "test_every")
#: Agent fields no run reads (the rig study's α is copied into ``alpha`` by the caller).
UNUSED_AGENT = ("alpha_rig",)
#: Setting one parameter implies another where the package has both (the critic's own rate
#: applies only with ``critic_step = "fixed"``).
IMPLIES: dict[str, dict[str, Any]] = {"critic_alpha": {"critic_step": "fixed"}}
_TABLE_KEYS = {"low", "high", "log", "step", "choices"}


class SpaceError(ValueError):
    """A search-space file is wrong; the message names the parameter and how to fix it."""


def _owner(name: str) -> tuple[str, dataclasses.Field] | None:
    if name == "selection":
        return "run", None  # type: ignore[return-value]
    for section, cls, excluded in (
        ("agent", AgentParams, UNUSED_AGENT),
        ("scheme", SchemeParams, FIXED_SCHEME),
    ):
        for f in fields(cls):
            if f.name == name and name not in excluded:
                return section, f
    return None


def tunable_names() -> list[str]:
    """Every name a space may use."""
    names = ["selection"]
    names += [f.name for f in fields(AgentParams) if f.name not in UNUSED_AGENT]
    names += [f.name for f in fields(SchemeParams) if f.name not in FIXED_SCHEME]
    return names


@dataclass(frozen=True)
class Dimension:
    """One parameter's range: ``kind`` is "float", "int" or "categorical"."""

    name: str
    section: str  # "agent", "scheme" or "run"
    kind: str
    low: float | int | None = None
    high: float | int | None = None
    log: bool = False
    step: int | None = None
    choices: tuple[Any, ...] = ()

    def contains(self, value: Any) -> bool:
        if self.kind == "categorical":
            return value in self.choices
        if isinstance(value, bool) or not isinstance(value, int | float):
            return False
        if not self.low <= value <= self.high:  # type: ignore[operator]
            return False
        return self.kind != "int" or (
            float(value).is_integer() and (int(value) - self.low) % (self.step or 1) == 0
        )

    def describe(self) -> str:
        if self.kind == "categorical":
            return "{" + ", ".join(map(str, self.choices)) + "}"
        scale = ", log" if self.log else ""
        step = f", step {self.step}" if self.step and self.step != 1 else ""
        return f"[{self.low:g}, {self.high:g}]{scale}{step}"


@dataclass(frozen=True)
class Space:
    """An ordered set of dimensions and the source it came from."""

    dimensions: tuple[Dimension, ...]
    source: str

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(d.name for d in self.dimensions)

    def suggest(self, trial: Any) -> dict[str, Any]:
        """Draw one point from an Optuna trial (``trial.suggest_*``)."""
        out: dict[str, Any] = {}
        for d in self.dimensions:
            if d.kind == "categorical":
                out[d.name] = trial.suggest_categorical(d.name, list(d.choices))
            elif d.kind == "int":
                out[d.name] = trial.suggest_int(
                    d.name, int(d.low), int(d.high), step=d.step or 1, log=d.log
                )
            else:
                out[d.name] = trial.suggest_float(d.name, float(d.low), float(d.high), log=d.log)
        return out

    def distributions(self) -> dict[str, Any]:
        """The same dimensions as Optuna distributions (for ``create_trial``)."""
        import optuna

        dist: dict[str, Any] = {}
        for d in self.dimensions:
            if d.kind == "categorical":
                dist[d.name] = optuna.distributions.CategoricalDistribution(list(d.choices))
            elif d.kind == "int":
                dist[d.name] = optuna.distributions.IntDistribution(
                    int(d.low), int(d.high), log=d.log, step=d.step or 1
                )
            else:
                dist[d.name] = optuna.distributions.FloatDistribution(
                    float(d.low), float(d.high), log=d.log
                )
        return dist

    def baseline(self, config: RunConfig) -> dict[str, Any]:
        """The values ``config`` has for each dimension, where the dimension contains them."""
        values = {d.name: _current(config, d) for d in self.dimensions}
        return {
            name: v
            for name, v in values.items()
            if self.by_name(name).contains(v) and v is not None
        }

    def by_name(self, name: str) -> Dimension:
        return next(d for d in self.dimensions if d.name == name)

    def to_dict(self) -> dict[str, dict[str, Any]]:
        """The space as a TOML-ready mapping (what a ``--space`` file holds)."""
        out: dict[str, dict[str, Any]] = {}
        for d in self.dimensions:
            if d.kind == "categorical":
                out[d.name] = {"choices": list(d.choices)}
            else:
                t: dict[str, Any] = {"low": d.low, "high": d.high}
                if d.log:
                    t["log"] = True
                if d.step and d.step != 1:
                    t["step"] = d.step
                out[d.name] = t
        return out


def _current(config: RunConfig, d: Dimension) -> Any:
    if d.name == "critic_alpha" and getattr(config.agent, "critic_step", "fixed") == "alpha":
        return config.agent.alpha  # the critic's effective rate: the same runs as the baseline
    if d.section == "run":
        return getattr(config, d.name)
    return getattr(config.agent if d.section == "agent" else config.scheme, d.name)


def apply(config: RunConfig, params: dict[str, Any]) -> RunConfig:
    """``config`` with the space's values set (``selection``, ``[agent]`` and ``[scheme]``)."""
    agent: dict[str, Any] = {}
    scheme: dict[str, Any] = {}
    run: dict[str, Any] = {}
    agent_fields = {f.name for f in fields(AgentParams)}
    for name, value in params.items():
        found = _owner(name)
        if found is None:
            raise SpaceError(f"unknown parameter {name!r}")
        section = found[0]
        {"agent": agent, "scheme": scheme, "run": run}[section][name] = value
        for implied, v in IMPLIES.get(name, {}).items():
            if implied in agent_fields and implied not in params:
                agent[implied] = v
    cfg = dataclasses.replace(
        config,
        agent=config.agent.replace(**agent) if agent else config.agent,
        scheme=config.scheme.replace(**scheme) if scheme else config.scheme,
        **run,
    )
    return cfg


# ----------------------------------------------------------------------------- reading
def _type_name(value: Any) -> str:
    return type(value).__name__


def _check_value(config: RunConfig, name: str, value: Any, what: str | None = None) -> None:
    """Raise SpaceError unless ``value`` is in the parameter's own domain (its type, its
    physical range in ``airsled params`` and what the run needs of it); ``what`` names the
    value in the message (default ``name = value``)."""
    try:
        apply(config, {name: value})
    except (ParameterError, ValueError) as exc:
        what = what or f"{name} = {value!r}"
        raise SpaceError(f"{what} is outside its domain: {exc}") from None


def _dimension(
    name: str, table: Any, config: RunConfig, source: str, lenient: bool = False
) -> Dimension:
    where = f"{source}: [{name}]"
    if not isinstance(table, dict):
        raise SpaceError(f"{where} must be a table with low/high or choices, got {table!r}")
    unknown = set(table) - _TABLE_KEYS
    if unknown:
        raise SpaceError(
            f"{where}: unknown key {sorted(unknown)[0]!r}; a range has low, high, log, step or "
            "choices"
        )
    section, f = _owner(name)  # type: ignore[misc]
    default = getattr(config, name) if section == "run" else f.default
    if "choices" in table:
        if set(table) - {"choices"}:
            raise SpaceError(f"{where}: give either choices or low/high, not both")
        choices = table["choices"]
        if not isinstance(choices, list) or not choices:
            raise SpaceError(f"{where}: choices must be a non-empty list, got {choices!r}")
        if len(set(map(repr, choices))) != len(choices):
            raise SpaceError(f"{where}: choices repeat: {choices!r}")
        want = str if section == "run" else type(default)
        for c in choices:
            ok = isinstance(c, want) and not (isinstance(c, bool) and want is not bool)
            if want is float and isinstance(c, int) and not isinstance(c, bool):
                ok = True
            if not ok:
                raise SpaceError(
                    f"{where}: choice {c!r} is {_type_name(c)}, {name} takes {want.__name__}"
                )
            if section == "run" and c not in SELECTIONS:
                raise SpaceError(
                    f"{where}: unknown selection {c!r}; choose from stochastic, deterministic"
                )
            _check_value(config, name, float(c) if want is float else c)
        values = tuple(float(c) if want is float else c for c in choices)
        return Dimension(name, section, "categorical", choices=values)
    if "low" not in table or "high" not in table:
        raise SpaceError(f"{where}: a range needs both low and high (or give choices)")
    if section == "run" or isinstance(default, bool | str):
        raise SpaceError(f"{where}: {name} is a choice; give choices = [...] instead of a range")
    is_int = isinstance(default, int)
    low, high = table["low"], table["high"]
    for key, v in (("low", low), ("high", high)):
        bad = isinstance(v, bool) or not isinstance(v, int if is_int else int | float)
        if bad:
            kind = "an integer" if is_int else "a number"
            raise SpaceError(f"{where}: {key} must be {kind}, got {_type_name(v)} {v!r}")
        if not is_int and not math.isfinite(v):
            raise SpaceError(f"{where}: {key} must be finite, got {v!r}")
    log = table.get("log", False)
    if not isinstance(log, bool):
        raise SpaceError(f"{where}: log must be true or false, got {log!r}")
    step = table.get("step")
    if step is not None:
        if not is_int:
            raise SpaceError(f"{where}: step applies to integer parameters only")
        if isinstance(step, bool) or not isinstance(step, int) or step < 1:
            raise SpaceError(f"{where}: step must be a positive integer, got {step!r}")
        if log and step != 1:
            raise SpaceError(f"{where}: a log range cannot have a step")
    if lenient and is_int:  # the default space: raise the low end to what the package takes
        while low < high:
            try:
                _check_value(config, name, low)
                break
            except SpaceError:
                low += 1
    if not low < high:
        raise SpaceError(f"{where}: empty range, low ({low!r}) must be below high ({high!r})")
    if log and low <= 0:
        raise SpaceError(f"{where}: a log range needs low > 0, got {low!r}")
    for key, v in (("low", low), ("high", high)):  # both ends inside the parameter's range
        _check_value(config, name, float(v) if not is_int else v, f"{where}: {key} = {v!r}")
    return Dimension(
        name,
        section,
        "int" if is_int else "float",
        low=low if is_int else float(low),
        high=high if is_int else float(high),
        log=log,
        step=step,
    )


def parse_space(data: dict[str, Any], config: RunConfig, source: str) -> Space:
    """A Space from a parsed TOML mapping; every name, type and endpoint checked."""
    if not data:
        raise SpaceError(f"{source}: the space is empty; give at least one [parameter] table")
    known = tunable_names()
    dims = []
    for name, table in data.items():
        if _owner(name) is None:
            close = [k for k in known if k.startswith(name[:4])] or known[:8]
            raise SpaceError(
                f"{source}: unknown parameter {name!r}; tunable names include {', '.join(close)}"
            )
        dims.append(_dimension(name, table, config, source))
    return Space(tuple(dims), source)


def _read(path: Path) -> dict[str, Any]:
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise SpaceError(f"{path}: no such file") from None
    except tomllib.TOMLDecodeError as exc:
        raise SpaceError(f"{path}: not valid TOML ({exc})") from None
    except OSError as exc:
        raise SpaceError(f"{path}: cannot read ({exc.strerror})") from None


def load_space(path: str | Path, config: RunConfig) -> Space:
    """Read and check a ``--space`` file against the study's base configuration."""
    return parse_space(_read(Path(path)), config, str(path))


def _relevant(name: str, config: RunConfig, selections: set[str]) -> bool:
    algos, variants = set(config.algos), set(config.variants)
    if name in ("lambda_w", "lambda_theta"):
        return "a2c-lambda" in algos
    if name in ("clip_epsilon", "ppo_epochs"):
        return "ppo" in algos
    if name == "alpha_op_factor":
        return "offpac" in variants
    if name == "alpha_er_factor_a2c":
        return "er" in variants and bool(algos & {"a2c", "a2c-lambda"})
    if name == "alpha_er_factor_ppo":
        return "er" in variants and "ppo" in algos
    if name in ("replay_draws", "replay_episodes"):
        return "er" in variants
    if name == "epsilon":
        return "deterministic" in selections
    return True


def default_space(config: RunConfig) -> Space:
    """The documented default space, trimmed to what can change the runs of ``config``."""
    text = resources.files("airsled").joinpath("data", DEFAULT_SPACE).read_text()
    data = tomllib.loads(text)
    sel = data.get("selection", {}).get("choices", [config.selection])
    dims = []
    for name, table in data.items():
        if _owner(name) is None:  # e.g. critic_alpha on a package without a critic rate
            continue
        if not _relevant(name, config, set(sel)):
            continue
        dims.append(_dimension(name, table, config, "default space", lenient=True))
    return Space(tuple(dims), "default")
