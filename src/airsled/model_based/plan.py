"""*plan*: each exploration episode identifies the rig model from the run's own transitions
and plans a controller on it; the next training episode follows the plan (docs/model_based.md).

The model is :func:`airsled.identify.identify_profile` on every transition before the
exploration episode (:mod:`.episodes`); the controller is the latency-aware DP of
:func:`airsled.control.plan_controller` (``"dp"``: the Bellman recursion of docs/optimal.md on
the model's mean step, its lookahead at the state one step on where the model has latency),
acting on what the rig measures through the Kalman estimator on the same model
(:mod:`airsled.control.estimator`). Planning runs in the identification's thread, beside the
exploration episode.

What the learner learns. A training (and test) episode that follows the plan is, for the
learner, an episode of a deterministic behaviour policy: each step is an off-policy update
(``learn_off_policy``, the learner's Off-PAC step, paper §3.2, with b(A|S) = 1), so its weights
follow what the plan does without acting. Exploration episodes teach the learner nothing (as
in the base variant; their steps are data for the model). Before the first model, training
episodes follow the learner and it learns on-policy, as in the base variant.

What is deployed. The control test (paper §5, Fig. 6) of a *plan* run runs the controller
planned on the run's last model (``plans/RUN.json`` of the run directory holds it), reset at
rest (:func:`deployed`, which the registry entry names); a run that never identified a model is
tested on its learner's greedy policy.
"""

from __future__ import annotations

from typing import Any

from airsled.model_based.episodes import ModelBasedEpisodes

__all__ = ["DeployedPlan", "PlanEpisodes", "deployed", "make_episodes", "planned_controller"]


def planned_controller(profile: Any) -> Any:
    """The controller *plan* plans on a model: the latency-aware DP with its estimator."""
    from airsled.control import plan_controller

    return plan_controller(profile, "dp")


class PlanEpisodes(ModelBasedEpisodes):
    """*plan*'s Python side: the model, the controller planned on it, and which episodes
    follow it."""

    name = "plan"

    def __init__(self, run: Any) -> None:
        super().__init__(run)
        self._controller: Any = None

    def derive(self, profile: Any) -> Any:
        return planned_controller(profile)

    def adopt(self, derived: Any) -> None:
        self._controller = derived

    def restore(self) -> None:
        self._controller = None  # planned again from the saved model when first needed

    @property
    def controller(self) -> Any:
        """The controller planned on the newest model (None before the first)."""
        if self._controller is None and self.changes is not None:
            self._controller = planned_controller(self.profile)
        return self._controller

    def training_controller(self, obs: Any) -> Any:
        """The controller a training episode starting at the measured ``obs`` follows, reset
        there with the rig's pending action; None: follow the learner (no model yet)."""
        controller = self.controller
        if controller is None:
            return None
        _, _, pending = self.last_measured()
        controller.reset(obs, pending=pending)
        return controller

    def use(self, run: Any, episode: int, entry: dict[str, Any]) -> None:
        c = self._controller
        if entry["identified"] and c is not None:
            entry["plan_seconds"] = round(float(c.info.get("plan_seconds", float("nan"))), 4)


def make_episodes(run: Any) -> PlanEpisodes:
    return PlanEpisodes(run)


class DeployedPlan:
    """What a *plan* run deploys on the control test: its controller, reset at rest."""

    def __init__(self, controller: Any) -> None:
        self.controller = controller

    def rollout(self, profile: Any, x0: float, seed: int, steps: int) -> tuple[float, Any]:
        """One start of the control test (paper §5, Fig. 6): (summed reward, measured x)."""
        from airsled.control.controller import control_run

        total, xs, _ = control_run(self.controller.fresh(), profile, x0, seed, steps)
        return total, xs


def deployed(profile: Any, plan: dict[str, Any]) -> DeployedPlan | None:
    """The policy a *plan* run deploys, from its ``plans/RUN.json`` (``plan``) on the run's
    configured ``profile``: the controller planned on its last model; None when it identified
    none (its learner is tested then)."""
    if plan.get("model") is None:
        return None
    return DeployedPlan(planned_controller(profile.replace(**plan["model"])))
