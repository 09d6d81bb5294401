"""The options of ``airsled generalize``, checked before anything heavy is imported.

The shared flags of every study command are :class:`airsled.studies.options.StudyOptions`
(one grammar: ``--quick``, ``--seeds 0-9``, ``--n-seeds 10``, ``--jobs``, ``--out`` and
``--overwrite``); this module adds the study's own. Only the standard library is imported here,
so that a bad flag is refused at once (tests/test_cli_startup.py).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from airsled.studies.options import StudyError, StudyOptions

__all__ = ["ALPHA_SCALING", "ALPHA_SCALINGS", "CONDITIONS", "FULL_SEEDS", "GeneralizeOptions"]

#: the four conditions of the study, at an equal budget of steps (docs/generalize.md)
CONDITIONS = ("oracle", "reset-free", "scheme", "scheme-updates")
FULL_SEEDS = tuple(range(10))  # ten seeds per cell (docs/generalize.md)
#: How the linear learners take Table 1's step sizes to a basis of n features (a reading;
#: :func:`airsled.studies.generalize.learners.linear_params`, docs/generalize.md "Step sizes
#: on a larger basis"): "features" scales them by 16 / n, "none" keeps them as given.
ALPHA_SCALINGS = ("features", "none")
ALPHA_SCALING = "features"  # the default, by the evidence in docs/generalize.md


@dataclass(frozen=True)
class GeneralizeOptions(StudyOptions):
    """The flags of ``airsled generalize``: the shared ones of every study command
    (:class:`~airsled.studies.options.StudyOptions`: ``--quick``, ``--seeds``, ``--n-seeds``,
    ``--jobs``, ``--out``/``--overwrite``), and the study's own: the envs, learners and
    conditions, the budget of steps and the evaluation cadence, a Ray cluster."""

    envs: tuple[str, ...] = ()
    learners: tuple[str, ...] = ()
    conditions: tuple[str, ...] = CONDITIONS
    budget: int | None = None
    eval_every: int | None = None
    ray: str | None = None
    alpha_scaling: str = ALPHA_SCALING

    name: ClassVar[str] = "generalize"
    min_seeds: ClassVar[int] = 2  # a bootstrap CI over seeds

    def __post_init__(self) -> None:
        super().__post_init__()
        for flag, value in (("--budget", self.budget), ("--eval-every", self.eval_every)):
            if value is not None and value < 1:
                raise StudyError(f"{flag} must be >= 1 step, got {value}")
        if self.alpha_scaling not in ALPHA_SCALINGS:
            raise StudyError(
                f"--alpha-scaling must be one of {', '.join(ALPHA_SCALINGS)}, got "
                f"{self.alpha_scaling!r}"
            )

    @property
    def run_seeds(self) -> tuple[int, ...]:
        """``--seeds``, else 0..N-1 for ``--n-seeds`` N, else the shared ``--quick`` count
        (:data:`airsled.studies.options.QUICK_SEEDS`), else :data:`FULL_SEEDS`."""
        return self.seed_list(len(FULL_SEEDS))

    def own_args(self) -> list[str]:
        """The study's own flags on a command line that reruns these options."""
        args = [a for e in self.envs for a in ("--env", e)]
        args += [a for n in self.learners for a in ("--learner", n)]
        for flag, value in (("--budget", self.budget), ("--eval-every", self.eval_every)):
            if value is not None:
                args += [flag, str(value)]
        if self.ray:
            args += ["--ray", self.ray]
        if self.alpha_scaling != ALPHA_SCALING:
            args += ["--alpha-scaling", self.alpha_scaling]
        return args
