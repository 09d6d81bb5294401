"""The options every study command shares, and their one grammar (README, "One grammar").

``reproduce``, ``readings`` and ``rig-fit`` (and the study commands to come) take the same flags
with the same meaning, checked here once (:class:`StudyOptions`):

``--quick``            a reduced run for CI and tests, not for conclusions: :data:`QUICK_EPISODES`
                       episodes per run, :data:`QUICK_SEEDS` seeds, the small grids;
``--seeds LIST``       the seeds, as everywhere: ``0-9``, ``0,3,7`` or ``0-4,10`` (``train`` and
                       ``tune`` read them the same way, :func:`airsled.config.parse_seeds`);
``--n-seeds N``        the same as ``--seeds 0-(N-1)``: a count has its own name;
``--episodes N``       episodes per run (paper: 101);
``--jobs N``           parallel runs (0: all cores);
``--set KEY=VALUE``    a parameter or reading with its section, ``rig.track_ends=bounce``;
``--rig-profile FILE`` a rig profile for the studies on the realistic model;
``--out DIR``, ``--overwrite``  the output rule of :mod:`airsled.experiments.outdir`.

Old spellings keep working for one release, each with a one-line notice on stderr
(:func:`deprecated`): a bare count to ``--seeds`` (``--seeds 5``: write ``--n-seeds 5``), a
bare key to ``--set`` (``track_ends=bounce``: write ``rig.track_ends=bounce``).

Only the standard library is imported here (the parameter names are read from
:mod:`airsled.params` when a bare key needs them), so that a bad flag is refused at once.
"""

from __future__ import annotations

import os
import shlex
import sys
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

__all__ = [
    "MIN_EPISODES",
    "PAPER_EPISODES",
    "QUICK_EPISODES",
    "QUICK_SEEDS",
    "StudyError",
    "StudyOptions",
    "deprecated",
    "parse_seed_list",
    "seeds_or_count",
    "parse_settings",
    "parse_value",
]

QUICK_SEEDS = 3  # --quick: seeds per study (the machinery only)
QUICK_EPISODES = 21  # --quick: test episodes 0, 4, ..., 20 (six, so "early" = tests 1-5)
PAPER_EPISODES = 101  # paper §3.3: 101 episodes per run
MIN_EPISODES = 5  # two test episodes (0 and 4): the least a learning curve needs
SECTIONS = ("rig", "agent", "scheme")  # the parameter sections a --set key names


class StudyError(ValueError):
    """An option of a study command is wrong; the message says how to fix it (exit code 2)."""


def deprecated(old: str, new: str) -> None:
    """The one-line notice of an old spelling that still works for this release."""
    print(
        f"airsled: warning: {old} is deprecated and will stop working in the next release; "
        f"write {new}",
        file=sys.stderr,
    )


# --------------------------------------------------------------------------------------
# The grammar of --seeds and --set
# --------------------------------------------------------------------------------------
def parse_seed_list(
    text: str | None, flag: str = "--seeds", count_flag: str = "--n-seeds"
) -> tuple[tuple[int, ...] | None, int | None]:
    """``--seeds TEXT`` as (seeds, count): a list or ranges give the seeds; a bare number N is
    the old spelling of a count (``count_flag N``), kept for one release with a notice."""
    if text is None:
        return None, None
    stripped = text.strip()
    if stripped.isascii() and stripped.isdigit() and int(stripped) > 0:  # 0: never a count
        n = int(stripped)
        deprecated(f"{flag} {n} as a number of seeds", f"{count_flag} {n} (or {flag} 0-{n - 1})")
        return None, n
    from airsled.config import ConfigError, parse_seeds

    try:
        return parse_seeds(text), None
    except ConfigError as exc:
        raise StudyError(f"{flag}: {exc}") from None


def seeds_or_count(
    text: str | None, n_seeds: int | None, flag: str = "--seeds", count_flag: str = "--n-seeds"
) -> tuple[tuple[int, ...] | None, int | None]:
    """A study command's ``--seeds TEXT`` and ``--n-seeds N`` as (seeds, count), at most one
    of them given (:func:`parse_seed_list` reads the text, an old bare count included)."""
    seeds, count = parse_seed_list(text, flag, count_flag)
    if count is not None and n_seeds is not None:
        raise StudyError(
            f"{flag} {count} (a number of seeds) and {count_flag} {n_seeds}: give one of them"
        )
    return seeds, count if count is not None else n_seeds


def parse_value(text: str) -> Any:
    """A --set value: a TOML scalar (true, 0.5, 4, "x") or else the bare string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def parse_settings(items: Sequence[str] | None) -> tuple[tuple[str, Any], ...]:
    """``--set SECTION.KEY=VALUE`` items as (dotted key, value) pairs. A bare key that names a
    rig parameter is the old spelling of ``rig.KEY`` (kept for one release, with a notice)."""
    out = []
    for item in items or ():
        key, eq, value = item.partition("=")
        key = key.strip()
        if not eq or not key or not value.strip():
            raise StudyError(f"--set takes KEY=VALUE (e.g. rig.track_ends=bounce), got {item!r}")
        if "." not in key:
            from airsled.params import RigProfile

            if key not in {f for f in RigProfile.__dataclass_fields__}:
                raise StudyError(
                    f"--set {item!r}: give the key with its section, e.g. rig.{key} (a section "
                    "is rig, agent or scheme; airsled params lists the keys)"
                )
            deprecated(f"--set {key}=... (a key without its section)", f"--set rig.{key}=...")
            key = f"rig.{key}"
        out.append((key, parse_value(value.strip())))
    return tuple(out)


def _value_text(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    return str(value)


def seeds_text(seeds: Sequence[int]) -> str:
    """Seeds in the ``--seeds`` grammar: ``0-29`` for a range, else ``0,3,7``."""
    seeds = tuple(seeds)
    if len(seeds) > 1 and seeds == tuple(range(seeds[0], seeds[-1] + 1)):
        return f"{seeds[0]}-{seeds[-1]}"
    return ",".join(map(str, seeds))


# --------------------------------------------------------------------------------------
# The options
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class StudyOptions:
    """The flags every study command takes (module docstring); each study adds its own."""

    quick: bool = False
    seeds: tuple[int, ...] | None = None  # --seeds: exactly these seeds
    n_seeds: int | None = None  # --n-seeds: seeds 0..N-1
    episodes: int | None = None
    jobs: int = 0
    rig_profile: Path | None = None
    settings: tuple[tuple[str, Any], ...] = ()  # --set, in order
    overwrite: bool = False

    #: the command's name (``airsled NAME``), and the fewest seeds it can work with
    name: ClassVar[str] = ""
    min_seeds: ClassVar[int] = 1
    #: whether --n-seeds may come with --seeds (reproduce: how many of them the paper counts)
    count_within_list: ClassVar[bool] = False

    def __post_init__(self) -> None:
        why = f" ({'a CI needs two seeds' if self.min_seeds == 2 else 'at least one'})"
        if self.n_seeds is not None and self.n_seeds < self.min_seeds:
            raise StudyError(f"--n-seeds must be >= {self.min_seeds}{why}, got {self.n_seeds}")
        if self.seeds is not None and len(self.seeds) < self.min_seeds:
            raise StudyError(
                f"--seeds must give at least {self.min_seeds} seeds{why}, got {len(self.seeds)}"
            )
        if self.seeds is not None and self.n_seeds is not None and not self.count_within_list:
            raise StudyError("give --seeds or --n-seeds, not both")
        if self.episodes is not None and self.episodes < MIN_EPISODES:
            raise StudyError(
                f"--episodes must be >= {MIN_EPISODES} (test episodes 0 and 4 at least), "
                f"got {self.episodes}"
            )
        from airsled.config import ConfigError, check_jobs

        try:
            check_jobs(self.jobs)
        except ConfigError as exc:
            raise StudyError(str(exc)) from None

    def seed_list(self, default: int) -> tuple[int, ...]:
        """The seeds to run: ``--seeds``, else 0..N-1 for ``--n-seeds`` N, else ``--quick``'s
        count, else ``default``."""
        if self.seeds is not None:
            return self.seeds
        if self.n_seeds is not None:
            return tuple(range(self.n_seeds))
        return tuple(range(QUICK_SEEDS if self.quick else default))

    @property
    def n_episodes(self) -> int:
        if self.episodes is not None:
            return self.episodes
        return QUICK_EPISODES if self.quick else PAPER_EPISODES

    @property
    def n_jobs(self) -> int:
        return self.jobs or os.cpu_count() or 1

    def shared_args(self) -> list[str]:
        """The flags of this class on a command line that reruns these options."""
        args = ["--quick"] if self.quick else []
        if self.seeds is not None:
            args += ["--seeds", seeds_text(self.seeds)]
        if self.n_seeds is not None:
            args += ["--n-seeds", str(self.n_seeds)]
        if self.episodes is not None:
            args += ["--episodes", str(self.episodes)]
        if self.jobs:
            args += ["--jobs", str(self.jobs)]
        if self.rig_profile is not None:
            args += ["--rig-profile", str(self.rig_profile)]
        for key, value in self.settings:
            args += ["--set", f"{key}={_value_text(value)}"]
        return args

    def command_line(self, out: Path, *own: str) -> str:
        """The command that reruns these options into ``out``; ``own``: the study's flags."""
        args = ["airsled", self.name, "--out", str(out), *self.shared_args(), *own]
        if self.overwrite:
            args.append("--overwrite")
        return shlex.join(args)
