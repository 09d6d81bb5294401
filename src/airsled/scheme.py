"""Algorithm 1: the pseudo-episodic scheme, one run of N episodes on any rig.

Even episodes are training episodes of ``train_steps`` steps that follow pi and update at every
step; every ``test_every``-th of them (0, 4, ..., 100) is a *test episode*, whose return is the
learning curve (training still happens in it). Odd episodes are *exploration episodes* of
``explore_steps`` random actions, alternately from the six lowest and the six highest motor
values, with the safety zone near both ends; Off-PAC or experience replay learn during them.
The sled is never reset between episodes: each starts where the previous one ended.

One step is three compiled kernels: ``*_act`` (features, policy, choice), the rig step, and
``*_learn`` (reward and updates). The fully compiled episode loop (:func:`episode_kernel`) and
the Python-driven loop (:meth:`Run._python_episode`, which a physical rig needs) call the same
kernels in the same order on the same random streams, so a seed gives bit-identical results
either way.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from airsled.agents.a2c import a2c_update
from airsled.agents.a2c_lambda import a2c_lambda_update
from airsled.agents.offpac import offpac_update
from airsled.agents.policy import greedy, select_action, softmax_policy
from airsled.agents.ppo import ppo_update
from airsled.agents.replay import replay_push, replay_update
from airsled.agents.state import AgentState
from airsled.features import fourier_features, fourier_step_scale
from airsled.jit import kernel
from airsled.params import (
    AgentKernelParams,
    AgentParams,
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
    "SchemeKernelParams",
    "run_control_test",
    "TRAJECTORY_COLUMNS",
]

A2C, A2C_LAMBDA, PPO = 0, 1, 2
BASE, OFFPAC, ER = 0, 1, 2
TRAIN, EXPLORE = 0, 1
LOW, HIGH = 0, 1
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


class SchemeKernelParams(NamedTuple):
    safety_distance: float
    safety_velocity: float
    explore_half_size: int
    replay_draws: int

    @classmethod
    def from_params(cls, s: SchemeParams) -> SchemeKernelParams:
        return cls(
            float(s.safety_distance),
            float(s.safety_velocity),
            int(s.explore_half_size),
            int(s.replay_draws),
        )


# ------------------------------------------------------------------------ step kernels
@kernel
def train_act(ap, rp, x, v, theta, phi, probs, rng):
    """Follow pi: features of S, pi(.|S), the choice; returns (action, actor weight)."""
    fourier_features(rp, ap.fourier_order, ap.clip_features, x, v, phi)
    softmax_policy(theta, phi, probs)
    return select_action(probs, ap.deterministic, ap.epsilon, ap.mixture_ratio, rng)


@kernel
def train_learn(
    ap,
    rp,
    x,
    v,
    action,
    weight,
    x2,
    v2,
    terminal,
    theta,
    w,
    z_theta,
    z_w,
    transitions,
    actions,
    meta,
    phi,
    phi_next,
    probs,
    probs_scratch,
    grad_scratch,
):
    """Reward and the base algorithm's update; saves the quadruple for ER. Returns (R, clipped).

    ``terminal`` marks the last step of an episode when episode ends are treated as terminal
    (v(S') = 0 there; AgentParams.episode_end). The critic steps at ``ap.alpha_critic``
    (critic_step); with step_scaling = fourier the steps follow phi / ‖c‖ (``grad_scratch``).
    """
    r = rk.reward(rp, x2)
    fourier_features(rp, ap.fourier_order, ap.clip_features, x2, v2, phi_next)
    if terminal:
        phi_next[:] = 0.0
    grad = phi
    if ap.fourier_steps == 1:
        fourier_step_scale(ap.fourier_order, phi, grad_scratch)
        grad = grad_scratch
    clipped = 0
    if ap.algo == A2C:
        a2c_update(
            theta,
            w,
            phi,
            phi_next,
            r,
            action,
            probs,
            weight,
            ap.alpha,
            ap.gamma,
            ap.alpha_critic,
            grad,
        )
    elif ap.algo == A2C_LAMBDA:
        a2c_lambda_update(
            theta,
            w,
            z_theta,
            z_w,
            phi,
            phi_next,
            r,
            action,
            probs,
            weight,
            ap.alpha,
            ap.gamma,
            ap.lambda_w,
            ap.lambda_theta,
            ap.alpha_critic,
            grad,
        )
    else:
        _, _, clipped = ppo_update(
            theta,
            w,
            phi,
            phi_next,
            r,
            action,
            probs,
            weight,
            ap.alpha,
            ap.gamma,
            ap.clip_epsilon,
            ap.ppo_epochs,
            probs_scratch,
            ap.alpha_critic,
            grad,
        )
    if ap.variant == ER:
        replay_push(transitions, actions, meta, x, v, action, x2, v2, r)
    return r, clipped


@kernel
def explore_act(sk, rp, x, v, half, rng):
    """Random action from the active half, or the safety action; returns (A, b(A|S), override).

    Safety zone (paper §3.1): within ``safety_distance`` of an end, unless moving toward the
    centre at ``safety_velocity`` or more, the max (bottom end) or min (top end) action is forced.
    """
    top = rp.n_actions - 1
    if x < sk.safety_distance and v < sk.safety_velocity:
        return top, 1.0, 1
    if x > rp.track_length - sk.safety_distance and v > -sk.safety_velocity:
        return 0, 1.0, 1
    size = sk.explore_half_size
    offset = 0 if half == LOW else rp.n_actions - size
    a = offset + min(int(rng.random() * size), size - 1)
    return a, 1.0 / size, 0


@kernel
def explore_learn(
    ap,
    sk,
    rp,
    x,
    v,
    action,
    behaviour_prob,
    x2,
    v2,
    theta,
    w,
    transitions,
    actions,
    meta,
    phi,
    phi_next,
    probs,
    probs_scratch,
    grad_scratch,
    rng,
):
    """Reward and the exploration-episode update of the variant (Off-PAC, ER or none)."""
    r = rk.reward(rp, x2)
    if ap.variant == OFFPAC:
        fourier_features(rp, ap.fourier_order, ap.clip_features, x, v, phi)
        fourier_features(rp, ap.fourier_order, ap.clip_features, x2, v2, phi_next)
        softmax_policy(theta, phi, probs)
        grad = phi
        if ap.fourier_steps == 1:
            fourier_step_scale(ap.fourier_order, phi, grad_scratch)
            grad = grad_scratch
        offpac_update(
            theta,
            w,
            phi,
            phi_next,
            r,
            action,
            probs,
            behaviour_prob,
            ap.alpha_op,
            ap.gamma,
            ap.alpha_op_critic,
            grad,
        )
    elif ap.variant == ER:
        replay_update(
            theta,
            w,
            transitions,
            actions,
            meta,
            sk.replay_draws,
            ap.alpha_er,
            ap.gamma,
            ap.replay_critic,
            rp,
            ap.fourier_order,
            phi,
            phi_next,
            probs_scratch,
            rng,
            ap.alpha_er_critic,
            ap.clip_features,
            ap.fourier_steps,
            grad_scratch,
        )
    return r


@kernel
def episode_kernel(
    kind,
    half,
    n_steps,
    ap,
    sk,
    rp,
    rig_state,
    rig_rng,
    rng,
    theta,
    w,
    z_theta,
    z_w,
    transitions,
    actions,
    meta,
    phi,
    phi_next,
    probs,
    probs_scratch,
    grad_scratch,
    traj,
):
    """A whole episode on the simulated rig, compiled. Returns (return, overrides, ppo clips)."""
    x = rig_state[rk.X_MEAS]
    v = rig_state[rk.V_MEAS]
    if kind == TRAIN:
        z_theta[:] = 0.0
        z_w[:] = 0.0
    total = 0.0
    overrides = 0
    clips = 0
    record = traj.shape[0] > 0
    for t in range(n_steps):
        override = 0
        if kind == TRAIN:
            a, weight = train_act(ap, rp, x, v, theta, phi, probs, rng)
            x2, v2 = rk.step(rig_state, rp, a, rig_rng)
            terminal = ap.terminal_at_end == 1 and t == n_steps - 1
            r, c = train_learn(
                ap,
                rp,
                x,
                v,
                a,
                weight,
                x2,
                v2,
                terminal,
                theta,
                w,
                z_theta,
                z_w,
                transitions,
                actions,
                meta,
                phi,
                phi_next,
                probs,
                probs_scratch,
                grad_scratch,
            )
            clips += c
        else:
            a, b, override = explore_act(sk, rp, x, v, half, rng)
            x2, v2 = rk.step(rig_state, rp, a, rig_rng)
            r = explore_learn(
                ap,
                sk,
                rp,
                x,
                v,
                a,
                b,
                x2,
                v2,
                theta,
                w,
                transitions,
                actions,
                meta,
                phi,
                phi_next,
                probs,
                probs_scratch,
                grad_scratch,
                rng,
            )
            overrides += override
        if record:
            traj[t, 0] = x
            traj[t, 1] = v
            traj[t, 2] = a
            traj[t, 3] = r
            traj[t, 4] = override
            traj[t, 5] = x2
            traj[t, 6] = v2
            traj[t, 7] = rig_state[rk.X]
            traj[t, 8] = rig_state[rk.V]
        total += r
        x = x2
        v = v2
    return total, overrides, clips


@kernel
def greedy_rollout(theta, order, clip, rp, rig_state, rig_rng, n_steps, traj):
    """Greedy policy, no learning (the control test, Fig. 6). Returns the summed reward.
    ``clip``: the feature clip of AgentParams.feature_clip (1 = clip)."""
    n_actions, n_feat = theta.shape
    phi = np.empty(n_feat)
    probs = np.empty(n_actions)
    x = rig_state[rk.X_MEAS]
    v = rig_state[rk.V_MEAS]
    total = 0.0
    for t in range(n_steps):
        fourier_features(rp, order, clip, x, v, phi)
        softmax_policy(theta, phi, probs)
        a = greedy(probs)
        x2, v2 = rk.step(rig_state, rp, a, rig_rng)
        r = rk.reward(rp, x2)
        traj[t, 0] = x
        traj[t, 1] = v
        traj[t, 2] = a
        traj[t, 3] = r
        traj[t, 4] = 0
        traj[t, 5] = x2
        traj[t, 6] = v2
        total += r
        x = x2
        v = v2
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


class Run:
    """One run of Algorithm 1: an (algorithm, variant, selection) learner, a seed, and a rig.

    ``rig`` defaults to a :class:`SimulatedRig` of ``profile`` resting at ``scheme.start_x``.
    ``loop="compiled"`` runs each episode in one compiled call (simulated rigs only);
    ``loop="python"`` drives every step from Python, as a physical rig requires. Random streams:
    the agent's and the simulated rig's are independent children of ``SeedSequence(seed)``.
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
    ) -> None:
        self.algo, self.variant, self.selection, self.seed = algo, variant, selection, seed
        self.agent_params = agent or AgentParams()
        self.scheme = scheme or SchemeParams()
        self.ap: AgentKernelParams = self.agent_params.kernel_params(algo, variant, selection)
        self.sk = SchemeKernelParams.from_params(self.scheme)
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
        if loop not in ("compiled", "python"):
            raise ValueError(f"loop must be 'compiled' or 'python', got {loop!r}")
        if loop == "compiled" and not isinstance(rig, SimulatedRig):
            loop = "python"  # a physical rig is driven step by step
        self.loop = loop
        self.record_trajectories = record_trajectories
        self.state = AgentState.zeros(
            self.profile.n_actions,
            self.agent_params.fourier_order,
            self.scheme.replay_episodes * self.scheme.train_steps,
            self.agent_params.init_weight,
        )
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
        half = self.explore_half(e) if kind == EXPLORE else LOW
        traj = np.zeros((n_steps if self.record_trajectories else 0, len(TRAJECTORY_COLUMNS)))
        x0, v0 = self.rig.observe()
        if self.loop == "compiled":
            rig: SimulatedRig = self.rig  # type: ignore[assignment]
            s = self.state
            ret, overrides, clips = episode_kernel(
                kind,
                half,
                n_steps,
                self.ap,
                self.sk,
                self.rp,
                rig.state,
                rig.rng,
                self.rng,
                s.theta,
                s.w,
                s.z_theta,
                s.z_w,
                s.transitions,
                s.actions,
                s.meta,
                s.phi,
                s.phi_next,
                s.probs,
                s.probs_scratch,
                s.grad,
                traj,
            )
        else:
            ret, overrides, clips = self._python_episode(kind, half, n_steps, traj)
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

    def _python_episode(
        self, kind: int, half: int, n_steps: int, traj: np.ndarray
    ) -> tuple[float, int, int]:
        """The same episode as :func:`episode_kernel`, one Python iteration per step."""
        ap, sk, rp, s, rng = self.ap, self.sk, self.rp, self.state, self.rng
        x, v = self.rig.observe()
        if kind == TRAIN:
            s.z_theta[:] = 0.0
            s.z_w[:] = 0.0
        total, overrides, clips = 0.0, 0, 0
        record = traj.shape[0] > 0
        for t in range(n_steps):
            if self.should_stop is not None and self.should_stop():
                raise EpisodeAborted(f"episode {self.episode} stopped at step {t}")
            override = 0
            if kind == TRAIN:
                a, weight = train_act(ap, rp, x, v, s.theta, s.phi, s.probs, rng)
                x2, v2 = self.rig.step(a)
                terminal = ap.terminal_at_end == 1 and t == n_steps - 1
                r, c = train_learn(
                    ap,
                    rp,
                    x,
                    v,
                    a,
                    weight,
                    x2,
                    v2,
                    terminal,
                    s.theta,
                    s.w,
                    s.z_theta,
                    s.z_w,
                    s.transitions,
                    s.actions,
                    s.meta,
                    s.phi,
                    s.phi_next,
                    s.probs,
                    s.probs_scratch,
                    s.grad,
                )
                clips += c
            else:
                a, b, override = explore_act(sk, rp, x, v, half, rng)
                x2, v2 = self.rig.step(a)
                r = explore_learn(
                    ap,
                    sk,
                    rp,
                    x,
                    v,
                    a,
                    b,
                    x2,
                    v2,
                    s.theta,
                    s.w,
                    s.transitions,
                    s.actions,
                    s.meta,
                    s.phi,
                    s.phi_next,
                    s.probs,
                    s.probs_scratch,
                    s.grad,
                    rng,
                )
                overrides += override
            if record:
                tx, tv = (
                    self.rig.true_state()
                    if isinstance(self.rig, SimulatedRig)
                    else (np.nan, np.nan)
                )
                traj[t] = (x, v, a, r, override, x2, v2, tx, tv)
            total += r
            x, v = x2, v2
        return total, overrides, clips

    # ---------------------------------------------------------------- results & state
    @property
    def label(self) -> str:
        return f"{self.algo}/{self.variant}/{self.selection}/seed{self.seed}"

    def test_returns(self) -> np.ndarray:
        return np.array([r.ret for r in self.records if r.kind == "test"])

    def weights(self) -> dict[str, np.ndarray]:
        return {"theta": self.state.theta.copy(), "w": self.state.w.copy()}

    def get_state(self) -> dict[str, Any]:
        """Everything needed to continue this run bit for bit (for checkpoints)."""
        rig_state = self.rig.get_state() if hasattr(self.rig, "get_state") else None
        return {
            "episode": self.episode,
            "agent": self.state.arrays(),
            "rng": self.rng.bit_generator.state,
            "rig": rig_state,
            "records": [r.row() for r in self.records],
        }

    def set_state(self, saved: dict[str, Any]) -> None:
        self.episode = int(saved["episode"])
        self.state.load_arrays(saved["agent"])
        self.rng.bit_generator.state = saved["rng"]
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


def run_control_test(
    theta: np.ndarray,
    profile: RigProfile | None = None,
    x0: float = 0.2,
    steps: int = 400,
    seed: int = 0,
    order: int = 3,
    feature_clip: bool = True,
) -> tuple[float, np.ndarray]:
    """The paper's control test (Fig. 6): greedy policy, no learning, ``steps`` steps from rest
    at ``x0`` on a simulated rig. Returns (summed reward, trajectory (steps, 7)).
    ``feature_clip``: AgentParams.feature_clip == "clip" of the policy's learner."""
    profile = profile or RigProfile()
    rig = SimulatedRig(profile, np.random.default_rng(seed), start_x=x0)
    traj = np.zeros((steps, len(TRAJECTORY_COLUMNS)))
    theta = np.ascontiguousarray(theta, dtype=np.float64)
    total = greedy_rollout(
        theta, order, int(feature_clip), rig.kernel_params, rig.state, rig.rng, steps, traj
    )
    return float(total), traj
