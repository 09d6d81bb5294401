"""Algorithm 1: the pseudo-episodic scheme, one run of N episodes on any rig.

Even episodes are training episodes of ``train_steps`` steps that follow pi and update at every
step; every ``test_every``-th of them (0, 4, ..., 100) is a *test episode*, whose return is the
learning curve (training still happens in it). Odd episodes are *exploration episodes* of
``explore_steps`` steps of the exploration policy (paper §3.1: random actions alternately from
the six lowest and the six highest motor values, with the safety zone near both ends); the
variant's exploration-episode update (Off-PAC, experience replay or none, §3.2) learns during
them. The sled is never reset between episodes: each starts where the previous one ended.

The learner is any :class:`~airsled.learners.Learner` of the registry (:mod:`airsled.learners`).
A compiled one runs a whole episode on a simulated rig in one compiled call
(:func:`episode_kernel`); the Python-driven loop (:meth:`Run._python_episode`, which a physical
rig needs) calls the same kernels (the learner's ``record_*`` kernels, the rig step and the
reward) in the same order on the same random streams, so a seed gives bit-identical results
either way.

A model-based exploration-episode update (*plan*, *Dyna*: docs/model_based.md) also has a
Python side (:attr:`Run.model`) that the scheme calls before and after every episode: it
keeps the run's transitions, identifies the rig model during each exploration episode, and
(*plan*) gives the controller that the next training episode follows. Its runs take the
Python-driven loop.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from airsled.jit import kernel
from airsled.learners import kernels as lk
from airsled.learners.explore.halves import HIGH, LOW
from airsled.learners.registry import (
    ModelEpisodes,
    make_exploration_policy,
    make_learner,
    make_model_episodes,
)
from airsled.params import (
    AgentParams,
    FloatArray,
    ObsArray,
    RigKernelParams,
    RigProfile,
    SchemeParams,
)
from airsled.rig import Rig, SimulatedRig
from airsled.rig import kernels as rk

__all__ = [
    "Run",
    "EpisodeRecord",
    "EpisodeAborted",
    "HIGH",
    "LOW",
    "run_control_test",
    "run_greedy",
    "TRAJECTORY_COLUMNS",
]

TRAIN, EXPLORE = 0, 1
#: One row per step. ``true_x_next``/``true_v_next``: the model's true state after the step on
#: a simulated rig (what identifying a rig model needs), NaN on a physical rig.
TRAJECTORY_COLUMNS = (
    "x",
    "v",
    "action",
    "reward",
    "safety_override",
    "x_next",
    "v_next",
    "true_x_next",
    "true_v_next",
)


class EpisodeAborted(RuntimeError):
    """``Run.should_stop`` asked the Python-driven loop to stop inside an episode; the run's
    state is then mid-episode and must not be checkpointed."""


# ------------------------------------------------------------------------ compiled episodes
@kernel
def episode_kernel(
    kind: int,
    episode: int,
    n_steps: int,
    terminal_at_end: int,
    rec: lk.LearnerRecord,
    policy: tuple[object, ...],
    rp: RigKernelParams,
    rig_state: FloatArray,
    rig_rng: np.random.Generator,
    traj: FloatArray,
) -> tuple[float, int, int]:
    """A whole episode on the simulated rig, compiled. Returns (return, overrides, clips).

    ``rec``: the learner's record; ``policy``: the exploration policy; ``terminal_at_end``: the
    last training step is terminal (AgentParams.episode_end). ``traj``: (n_steps, 9) rows of
    :data:`TRAJECTORY_COLUMNS`, or (0, 9) to record nothing."""
    params, arrays, update, memory, rng = rec.params, rec.arrays, rec.update, rec.memory, rec.rng
    obs = np.empty(2)
    obs_next = np.empty(2)
    obs[0] = rig_state[rk.X_MEAS]
    obs[1] = rig_state[rk.V_MEAS]
    if kind == TRAIN:
        lk.start_train(params, arrays)
    total = 0.0
    overrides = 0
    clips = 0
    record = traj.shape[0] > 0
    for t in range(n_steps):
        override = 0
        if kind == TRAIN:
            a, weight = lk.act(params, arrays, obs, rng)
            x2, v2 = rk.step(rig_state, rp, a, rig_rng)
            obs_next[0] = x2
            obs_next[1] = v2
            r = rk.reward(rp, x2)
            terminal = terminal_at_end == 1 and t == n_steps - 1
            clips += lk.learn(params, arrays, obs, a, weight, r, obs_next, terminal, rng)
            lk.on_train_step(update, memory, params, arrays, obs, a, r, obs_next)
        else:
            a, b, override = lk.explore_action(policy, obs, episode, rng)
            x2, v2 = rk.step(rig_state, rp, a, rig_rng)
            obs_next[0] = x2
            obs_next[1] = v2
            r = rk.reward(rp, x2)
            lk.on_explore_step(update, memory, params, arrays, obs, a, b, r, obs_next, False, rng)
            overrides += override
        if record:
            _trajectory_row(traj, t, obs, a, r, override, x2, v2, rig_state)
        total += r
        obs[0] = x2
        obs[1] = v2
    return total, overrides, clips


@kernel
def _trajectory_row(
    traj: FloatArray,
    t: int,
    obs: ObsArray,
    a: int,
    r: float,
    override: int,
    x2: float,
    v2: float,
    rig_state: FloatArray,
) -> None:
    traj[t, 0] = obs[0]
    traj[t, 1] = obs[1]
    traj[t, 2] = a
    traj[t, 3] = r
    traj[t, 4] = override
    traj[t, 5] = x2
    traj[t, 6] = v2
    traj[t, 7] = rig_state[rk.X]
    traj[t, 8] = rig_state[rk.V]


@kernel
def explore_act(
    policy: tuple[object, ...], obs: ObsArray, episode: int, rng: np.random.Generator
) -> tuple[int, float, int]:
    """An exploration step's (action, b(A|S), override) for a learner without a record."""
    return lk.explore_action(policy, obs, episode, rng)


@kernel
def greedy_rollout(
    rec: lk.LearnerRecord,
    rp: RigKernelParams,
    rig_state: FloatArray,
    rig_rng: np.random.Generator,
    n_steps: int,
    traj: FloatArray,
) -> float:
    """The learner's greedy policy, no learning (the control test, Fig. 6). Returns the summed
    reward; ``traj`` gets the (n_steps, 9) trajectory."""
    params, arrays = rec.params, rec.arrays
    obs = np.empty(2)
    obs[0] = rig_state[rk.X_MEAS]
    obs[1] = rig_state[rk.V_MEAS]
    total = 0.0
    for t in range(n_steps):
        a = lk.greedy(params, arrays, obs)
        x2, v2 = rk.step(rig_state, rp, a, rig_rng)
        r = rk.reward(rp, x2)
        _trajectory_row(traj, t, obs, a, r, 0, x2, v2, rig_state)
        total += r
        obs[0] = x2
        obs[1] = v2
    return total


# ------------------------------------------------------------------------ the run
@dataclass
class EpisodeRecord:
    """What the scheme records of one episode."""

    episode: int
    kind: str  # "train", "test" or "explore"
    ret: float  # sum of rewards
    steps: int
    safety_overrides: int
    ppo_clips: int
    start_x: float
    start_v: float
    end_x: float
    end_v: float
    trajectory: np.ndarray | None = field(default=None, repr=False)
    #: the model's true end state on a simulated rig (None on a physical one): the pinned share
    end_true_x: float | None = None
    end_true_v: float | None = None

    def row(self) -> dict[str, Any]:
        return {
            "episode": self.episode,
            "kind": self.kind,
            "return": self.ret,
            "steps": self.steps,
            "safety_overrides": self.safety_overrides,
            "ppo_clips": self.ppo_clips,
            "start_x": self.start_x,
            "start_v": self.start_v,
            "end_x": self.end_x,
            "end_v": self.end_v,
        }


def observation_box(profile: RigProfile) -> tuple[np.ndarray, np.ndarray]:
    """The air sled's state box (paper §3.3): x in [0, L], v in [-v_max, v_max]."""
    return (
        np.array([0.0, -profile.v_max]),
        np.array([profile.track_length, profile.v_max]),
    )


class Run:
    """One run of Algorithm 1: a learner of the registry (algorithm, variant, selection), a
    seed, and a rig.

    ``rig`` defaults to a :class:`SimulatedRig` of ``profile`` resting at ``scheme.start_x``.
    ``loop="compiled"`` runs each episode in one compiled call (simulated rigs and compiled
    learners); ``loop="python"`` drives every step from Python, as a physical rig requires.
    ``learner_params``: the learner's own parameters (its registry entry's params class), if it
    has any. ``explore_policy``: a name of the exploration-policy registry. Random streams: the
    agent's and the simulated rig's are independent children of ``SeedSequence(seed)``.
    """

    def __init__(
        self,
        algo: str,
        variant: str,
        selection: str = "stochastic",
        seed: int = 0,
        agent: AgentParams | None = None,
        scheme: SchemeParams | None = None,
        profile: RigProfile | None = None,
        rig: Rig | None = None,
        loop: str = "compiled",
        record_trajectories: bool = False,
        learner_params: object = None,
        explore_policy: str = "halves",
    ) -> None:
        self.algo, self.variant, self.selection, self.seed = algo, variant, selection, seed
        self.agent_params = agent or AgentParams()
        self.scheme = scheme or SchemeParams()
        if loop not in ("compiled", "python"):
            raise ValueError(f"loop must be 'compiled' or 'python', got {loop!r}")
        agent_seq, rig_seq = np.random.SeedSequence(seed).spawn(2)
        self.rng = np.random.Generator(np.random.PCG64(agent_seq))
        if rig is None:
            rig = SimulatedRig(
                profile or RigProfile(),
                np.random.Generator(np.random.PCG64(rig_seq)),
                start_x=self.scheme.start_x,
            )
        self.rig = rig
        self.profile = rig.profile
        self.rp: RigKernelParams = self.profile.kernel_params()
        low, high = observation_box(self.profile)
        self.learner = make_learner(
            algo,
            variant,
            selection,
            low=low,
            high=high,
            n_actions=self.profile.n_actions,
            rng=self.rng,
            agent=self.agent_params,
            scheme=self.scheme,
            params=learner_params,
        )
        self.policy = make_exploration_policy(explore_policy, self.scheme, self.profile)
        self.terminal_at_end = int(self.agent_params.episode_end == "terminal")
        self._compiled = getattr(self.learner, "compiled", False)
        #: the Python side of a model-based update (plan, Dyna), None for the others
        self.model: ModelEpisodes | None = make_model_episodes(variant, self)
        if not (isinstance(rig, SimulatedRig) and self._compiled) or self.model is not None:
            loop = "python"  # a physical rig (or a Python learner) is driven step by step
        self.loop = loop
        self.record_trajectories = record_trajectories
        self.episode = 0
        self.records: list[EpisodeRecord] = []
        #: polled at every step of the Python-driven loop (Ctrl-C, rig faults)
        self.should_stop: Callable[[], bool] | None = None

    # ---------------------------------------------------------------- schedule
    @property
    def done(self) -> bool:
        return self.episode >= self.scheme.n_episodes

    def explore_half(self, episode: int) -> int:
        """Exploration episodes alternate the low and high halves, starting with the configured
        one (paper §3.1)."""
        k = (episode - 1) // 2
        first = LOW if self.scheme.first_explore_half == "low" else HIGH
        return first if k % 2 == 0 else 1 - first

    # ---------------------------------------------------------------- running
    def run(self, on_episode: Callable[[Run, EpisodeRecord], None] | None = None) -> Run:
        while not self.done:
            rec = self.run_episode()
            if on_episode is not None:
                on_episode(self, rec)
        return self

    def run_episode(self) -> EpisodeRecord:
        e = self.episode
        kind_name = self.scheme.episode_kind(e)
        kind = EXPLORE if kind_name == "explore" else TRAIN
        n_steps = self.scheme.explore_steps if kind == EXPLORE else self.scheme.train_steps
        rows = n_steps if self.record_trajectories or self.model is not None else 0
        traj = np.zeros((rows, len(TRAJECTORY_COLUMNS)))
        x0, v0 = self.rig.observe()
        if self.model is not None:
            self.model.start_episode(self, e, kind_name)
        if self.loop == "compiled":
            rig: SimulatedRig = self.rig  # type: ignore[assignment]
            ret, overrides, clips = episode_kernel(
                kind,
                e,
                n_steps,
                self.terminal_at_end,
                self.learner.record,
                self.policy,
                self.rp,
                rig.state,
                rig.rng,
                traj,
            )
        elif self.model is None:
            ret, overrides, clips = self._python_episode(kind_name, n_steps, traj)
        else:
            try:
                ret, overrides, clips = self._python_episode(kind_name, n_steps, traj)
            except BaseException:
                self.model.abandon(self)  # no identification outlives its episode
                raise
            self.model.end_episode(self, e, kind_name, traj)
        x1, v1 = self.rig.observe()
        rec = EpisodeRecord(
            e,
            kind_name,
            float(ret),
            n_steps,
            int(overrides),
            int(clips),
            x0,
            v0,
            x1,
            v1,
            traj if self.record_trajectories else None,
        )
        if isinstance(self.rig, SimulatedRig):
            rec.end_true_x, rec.end_true_v = self.rig.true_state()
        self.records.append(rec)
        self.episode += 1
        return rec

    def _python_episode(self, kind: str, n_steps: int, traj: np.ndarray) -> tuple[float, int, int]:
        """The same episode as :func:`episode_kernel`, one Python iteration per step, through
        the :class:`~airsled.learners.Learner` interface."""
        learner, rp, e = self.learner, self.rp, self.episode
        simulated = isinstance(self.rig, SimulatedRig)
        obs = np.array(self.rig.observe(), dtype=np.float64)
        learner.start_episode(kind)
        total, overrides, clips = 0.0, 0, 0
        record = traj.shape[0] > 0
        planned = None  # plan: the controller a training episode follows (docs/model_based.md)
        plans = getattr(self.model, "training_controller", None)  # a ModelEpisodes that plans
        if kind != "explore" and plans is not None:
            planned = plans(obs)
        for t in range(n_steps):
            if self.should_stop is not None and self.should_stop():
                raise EpisodeAborted(f"episode {self.episode} stopped at step {t}")
            override = 0
            if planned is not None:  # the plan acts; the learner learns off-policy, b(A|S) = 1
                a = planned.act(obs)
                x2, v2 = self.rig.step(a)
                obs_next = np.array((x2, v2))
                r = float(rk.reward(rp, x2))
                terminal = self.terminal_at_end == 1 and t == n_steps - 1
                learner.learn_off_policy(obs, a, 1.0, r, obs_next, terminal)
            elif kind != "explore":
                a, weight = learner.act(obs)
                x2, v2 = self.rig.step(a)
                obs_next = np.array((x2, v2))
                r = float(rk.reward(rp, x2))
                terminal = self.terminal_at_end == 1 and t == n_steps - 1
                clips += int(learner.learn(obs, a, weight, r, obs_next, terminal) or 0)
            else:
                if self._compiled:
                    a, b, override = lk.record_explore_action(self.policy, learner.record, obs, e)
                else:
                    a, b, override = explore_act(self.policy, obs, e, self.rng)
                x2, v2 = self.rig.step(a)
                obs_next = np.array((x2, v2))
                r = float(rk.reward(rp, x2))
                learner.learn_explore(obs, a, b, r, obs_next, False)
                overrides += override
            if record:  # (simulated: the rig is a SimulatedRig, which has true_state)
                true_x, true_v = self.rig.true_state() if simulated else (math.nan, math.nan)  # type: ignore[attr-defined]
                traj[t] = (obs[0], obs[1], a, r, override, x2, v2, true_x, true_v)
            total += r
            obs = obs_next
        return total, overrides, clips

    # ---------------------------------------------------------------- results & state
    @property
    def label(self) -> str:
        return f"{self.algo}/{self.variant}/{self.selection}/seed{self.seed}"

    @property
    def state(self) -> Any:
        """The learner's arrays by name (``state.theta``, ``state.transitions``, ...)."""
        return self.learner.state

    def test_returns(self) -> np.ndarray:
        return np.array([r.ret for r in self.records if r.kind == "test"])

    def weights(self) -> dict[str, np.ndarray]:
        weights: dict[str, np.ndarray] = self.learner.weights()  # a Learner's (registry: Any)
        return weights

    def get_state(self) -> dict[str, Any]:
        """Everything needed to continue this run bit for bit (for checkpoints)."""
        rig_state = self.rig.get_state() if hasattr(self.rig, "get_state") else None
        learner = self.learner.get_state()
        state = {
            "episode": self.episode,
            "agent": learner["arrays"],
            "rng": learner["rng"],
            "rig": rig_state,
            "records": [r.row() for r in self.records],
        }
        if self.model is not None:  # the transitions and the model (docs/model_based.md)
            state["model"] = self.model.get_state()
        return state

    def set_state(self, saved: dict[str, Any]) -> None:
        if self.model is not None:
            if saved.get("model") is None:
                raise KeyError(f"the saved state has no {self.variant} model")
            self.model.set_state(saved["model"])
        self.episode = int(saved["episode"])
        self.learner.set_state({"arrays": saved["agent"], "rng": saved["rng"]})
        if saved.get("rig") is not None and hasattr(self.rig, "set_state"):
            self.rig.set_state(saved["rig"])
        self.records = [
            EpisodeRecord(
                r["episode"],
                r["kind"],
                r["return"],
                r["steps"],
                r["safety_overrides"],
                r["ppo_clips"],
                r["start_x"],
                r["start_v"],
                r["end_x"],
                r["end_v"],
            )
            for r in saved["records"]
        ]


def run_greedy(
    learner: Any, profile: RigProfile, x0: float, steps: int, seed: int
) -> tuple[float, np.ndarray]:
    """``learner``'s greedy policy, no learning, ``steps`` steps from rest at ``x0`` on a
    simulated rig of ``profile`` (noise stream ``default_rng(seed)``). Returns (summed reward,
    trajectory (steps, 9) of :data:`TRAJECTORY_COLUMNS`)."""
    rig = SimulatedRig(profile, np.random.default_rng(seed), start_x=x0)
    traj = np.zeros((steps, len(TRAJECTORY_COLUMNS)))
    if getattr(learner, "compiled", False):
        total = greedy_rollout(learner.record, rig.kernel_params, rig.state, rig.rng, steps, traj)
        return float(total), traj
    total = 0.0
    obs = np.array(rig.observe())
    for t in range(steps):
        a = learner.greedy(obs)
        x2, v2 = rig.step(a)
        r = float(rk.reward(rig.kernel_params, x2))
        traj[t] = (obs[0], obs[1], a, r, 0, x2, v2, *rig.true_state())
        total += r
        obs = np.array((x2, v2))
    return total, traj


def run_control_test(
    theta: np.ndarray,
    profile: RigProfile | None = None,
    x0: float = 0.2,
    steps: int = 400,
    seed: int = 0,
    order: int = 3,
    feature_clip: bool = True,
) -> tuple[float, np.ndarray]:
    """The paper's control test (Fig. 6) of an actor-critic's actor ``theta``: greedy policy, no
    learning, ``steps`` steps from rest at ``x0`` on a simulated rig. Returns (summed reward,
    trajectory (steps, 9)). ``feature_clip``: AgentParams.feature_clip == "clip" of the policy's
    learner. Any other learner: :func:`run_greedy`."""
    profile = profile or RigProfile()
    agent = AgentParams(fourier_order=order, feature_clip="clip" if feature_clip else "none")
    low, high = observation_box(profile)
    learner = make_learner(
        "a2c",
        low=low,
        high=high,
        n_actions=profile.n_actions,
        rng=np.random.default_rng(0),
        agent=agent,
    )
    learner.set_weights({"theta": np.asarray(theta, dtype=np.float64), "w": learner.arrays.w})
    return run_greedy(learner, profile, x0, steps, seed)
