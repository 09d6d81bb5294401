"""What the model-based exploration-episode updates share (*plan*, :mod:`.plan`; *Dyna*,
:mod:`.dyna`; docs/model_based.md): the run's own transitions, and the rig model identified
from them during every exploration episode.

The paper's variants spend an exploration episode's time on learning (Off-PAC, ER; §3.2). A
model-based one spends it on the model: when an exploration episode starts, the transitions of
every episode before it (measured x, v, the action, the measured x', v' of each step, as the
step logs hold them) go to :func:`airsled.identify.identify_profile`, which fits the run's rig
profile to them (thrust curve, gravity, latency, wires, restitution, sensor noise; the rest from
the run's configured profile), in a thread beside the exploration episode: on a physical rig the
20 Hz loop goes on meanwhile, and the model must be ready when the episode ends (10 s on the
paper's scheme; :attr:`ModelBasedEpisodes.log` records the time it took). The data are fixed
when the thread starts, so the model is the same however long it takes: a seed gives the same
run on every rig and after every resume.

When the data cannot identify a model yet (too few or too short episodes; the paper's first
400-step training episode is enough), the update keeps the model it had (none at first) and
says so in its log (``identified: false`` and the reason): *plan* then follows the learner,
*Dyna* makes no simulated updates.

At a step these updates do nothing: their compiled half is the base variant's
(:mod:`airsled.learners.explore.none`), and their work is here, at the episodes' boundaries, so
their runs take the scheme's Python-driven loop.
"""

from __future__ import annotations

import contextlib
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["ModelBasedEpisodes", "ModelJob", "fitted_changes"]

#: the trajectory columns the buffer keeps (airsled.scheme.TRAJECTORY_COLUMNS: x, v, action,
#: reward, safety override, x', v', true x', true v')
_X, _V, _ACTION, _X_NEXT, _V_NEXT, _TRUE_X_NEXT = 0, 1, 2, 5, 6, 7


def fitted_changes(result: Any) -> dict[str, float | int]:
    """The profile fields an identification changed (its values that were not held), as
    :func:`airsled.identify.identify_profile` applies them to the base profile."""
    return {
        e.field: int(e.value) if e.field == "latency_steps" else float(e.value)
        for e in result.estimates.values()
        if not e.held
    }


@dataclass
class ModelJob:
    """One identification (and what the update derives from it), run in a thread."""

    episode: int  # the exploration episode it runs beside
    steps: int  # transitions it was given
    thread: threading.Thread | None = None
    changes: dict[str, float | int] | None = None  # None: not identified
    reason: str = ""
    derived: Any = None  # what the update built on the model (plan: the controller)
    seconds: dict[str, float] = field(default_factory=dict)
    error: BaseException | None = None


class ModelBasedEpisodes:
    """The Python side of a model-based update: the run's transitions, the model identified
    from them at each exploration episode, its log and its checkpointed state.

    The scheme calls :meth:`start_episode` before and :meth:`end_episode` after every
    episode (:class:`airsled.scheme.Run`). A subclass says what it builds on a new model
    (:meth:`derive`, in the identification's thread) and what it does with it when the
    exploration episode ends (:meth:`use`, on the scheme's thread)."""

    name = "model"

    def __init__(self, run: Any) -> None:
        self.base_profile = run.profile  # the configured profile: the fit's structure and start
        self.seed = int(run.seed)
        self._steps: list[np.ndarray] = []  # each episode's trajectory rows
        self._episodes: list[int] = []
        self._kinds: list[str] = []
        self.changes: dict[str, float | int] | None = None  # the newest identified model
        self.model_episode: int | None = None  # the exploration episode that identified it
        self.log: list[dict[str, Any]] = []
        self._job: ModelJob | None = None

    # ---------------------------------------------------------------- the model
    @property
    def profile(self) -> Any:
        """The newest identified rig profile (None before the first)."""
        if self.changes is None:
            return None
        return self.base_profile.replace(**self.changes)

    def transitions(self) -> dict[str, np.ndarray]:
        """Every step so far, as the columns :func:`airsled.identify.identify_profile` reads."""
        if not self._steps:
            return {}
        rows = np.concatenate(self._steps)
        lengths = [len(s) for s in self._steps]
        return {
            "episode": np.repeat(np.asarray(self._episodes, dtype=np.int64), lengths),
            "step": np.concatenate([np.arange(n) for n in lengths]),
            "kind": np.repeat(np.asarray(self._kinds), lengths),
            "action": rows[:, _ACTION],
            "x": rows[:, _X],
            "v": rows[:, _V],
            "x_next": rows[:, _X_NEXT],
            "v_next": rows[:, _V_NEXT],
            "true_x_next": rows[:, _TRUE_X_NEXT],
        }

    def last_measured(self) -> tuple[float, float, int]:
        """The measured (x', v') after the last step so far and the action sent then (the
        rig's pending action under latency); (nan, nan, 0) before the first step."""
        if not self._steps or len(self._steps[-1]) == 0:
            return float("nan"), float("nan"), 0
        last = self._steps[-1][-1]
        return float(last[_X_NEXT]), float(last[_V_NEXT]), int(last[_ACTION])

    def _identify(self, job: ModelJob, columns: dict[str, np.ndarray]) -> None:
        """The thread: identify, then :meth:`derive` (exceptions go back to the scheme's
        thread, which re-raises those that are not the data's fault)."""
        from airsled.identify import IdentifyError, identify_profile
        from airsled.params import ParameterError

        t0, cpu0 = time.perf_counter(), time.process_time()
        try:
            if not columns:
                raise IdentifyError("no transitions yet")
            result = identify_profile(columns, self.base_profile, n_boot=0, short_data="hold")
            job.changes = fitted_changes(result)
        except (IdentifyError, ParameterError) as exc:
            job.reason = str(exc)
        except BaseException as exc:  # noqa: BLE001 (a bug: raised where the scheme joins)
            job.error = exc
            return
        t1 = time.perf_counter()
        job.seconds["identify"] = t1 - t0
        if job.changes is not None:
            try:
                job.derived = self.derive(self.base_profile.replace(**job.changes))
            except BaseException as exc:  # noqa: BLE001
                job.error = exc
                return
            job.seconds["derive"] = time.perf_counter() - t1
        job.seconds["total"] = time.perf_counter() - t0
        # the process's CPU seconds meanwhile (its other threads' too: on a rig, the loop's)
        job.seconds["process_cpu"] = time.process_time() - cpu0

    # ---------------------------------------------------------------- the scheme's calls
    def start_episode(self, run: Any, episode: int, kind: str) -> None:
        """Before episode ``episode``: an exploration episode starts the identification on
        every transition so far."""
        if kind != "explore":
            return
        columns = self.transitions()
        job = ModelJob(episode, len(columns.get("step", ())))
        job.thread = threading.Thread(
            target=self._identify, args=(job, columns), name=f"{self.name}-{episode}", daemon=True
        )
        self._job = job
        job.thread.start()

    def end_episode(self, run: Any, episode: int, kind: str, trajectory: np.ndarray) -> None:
        """After episode ``episode``: keep its steps; after an exploration episode wait for its
        model and :meth:`use` it."""
        self._steps.append(np.array(trajectory, dtype=np.float64, copy=True))
        self._episodes.append(int(episode))
        self._kinds.append(kind)
        job = self._job
        if kind == "explore" and job is not None and job.episode == episode:
            waited = time.perf_counter()
            job.thread.join()  # type: ignore[union-attr]
            waited = time.perf_counter() - waited
            self._job = None
            if job.error is not None:
                raise job.error
            entry: dict[str, Any] = {
                "episode": episode,
                "transitions": job.steps,
                "identified": job.changes is not None,
                "seconds": {k: round(v, 4) for k, v in job.seconds.items()},
                "waited_after_episode_s": round(waited, 4),
            }
            if job.changes is not None:
                self.changes = dict(job.changes)
                self.model_episode = episode
                entry["model"] = dict(job.changes)
                self.adopt(job.derived)
            else:
                entry["reason"] = job.reason
                entry["kept"] = (
                    f"the model of exploration episode {self.model_episode}"
                    if self.model_episode is not None
                    else "no model yet"
                )
            self.log.append(entry)
            self.use(run, episode, entry)
            rearm = getattr(run.rig, "rearm", None)
            if rearm is not None:  # a physical rig: the wait is a pause, not a loop over-run
                rearm()

    def abandon(self, run: Any) -> None:
        """An episode stopped part-way (Ctrl-C, a rig fault): make the rig safe at once, then
        wait for a running identification, so that none outlives its episode."""
        if self._job is not None and self._job.thread is not None:
            with contextlib.suppress(Exception):  # the rig may be gone; its failsafe acts then
                run.rig.safe()
            self._job.thread.join()
        self._job = None

    # ---------------------------------------------------------------- subclasses
    def derive(self, profile: Any) -> Any:
        """What the update builds on a newly identified model (in the thread)."""
        return None

    def adopt(self, derived: Any) -> None:
        """Take what :meth:`derive` built (on the scheme's thread)."""

    def use(self, run: Any, episode: int, entry: dict[str, Any]) -> None:
        """At the end of exploration episode ``episode``, with :attr:`profile` the newest
        model (or None); ``entry`` is its line of the log (add to it what was done)."""

    def notes(self) -> list[str]:
        """What a user should be told about this run's models (one line each)."""
        missing = [e["episode"] for e in self.log if not e["identified"]]
        if not missing:
            return []
        first = next(e for e in self.log if not e["identified"])
        return [
            f"no model could be identified in exploration episode(s) "
            f"{', '.join(map(str, missing))} ({first['reason']})"
        ]

    # ---------------------------------------------------------------- checkpoints
    def get_state(self) -> dict[str, Any]:
        rows = np.concatenate(self._steps) if self._steps else np.zeros((0, 9))
        return {
            "arrays": {
                "steps": rows,
                "lengths": np.asarray([len(s) for s in self._steps], dtype=np.int64),
            },
            "doc": {
                "kinds": list(self._kinds),
                "episodes": list(self._episodes),
                "changes": self.changes,
                "model_episode": self.model_episode,
                "log": self.log,
            },
        }

    def set_state(self, state: dict[str, Any]) -> None:
        arrays, doc = state["arrays"], state["doc"]
        lengths = np.asarray(arrays["lengths"], dtype=np.int64)
        if len(lengths) != len(doc["episodes"]) or int(lengths.sum()) != len(arrays["steps"]):
            raise ValueError("the saved transitions do not match their episode list")
        bounds = np.r_[0, np.cumsum(lengths)]
        steps = arrays["steps"]
        self._steps = [np.array(steps[a:b]) for a, b in zip(bounds[:-1], bounds[1:], strict=True)]
        self._episodes = [int(e) for e in doc["episodes"]]
        self._kinds = [str(k) for k in doc["kinds"]]
        self.changes = None if doc["changes"] is None else dict(doc["changes"])
        self.model_episode = doc["model_episode"]
        self.log = list(doc["log"])
        self._job = None
        self.restore()

    def restore(self) -> None:
        """Rebuild what :meth:`derive` built, from :attr:`profile` (after a resume)."""
