"""Algorithm 1's loop for a learner of the scheme on any pseudo-episodic environment.

A learner (``airsled.learners.Learner``: ``start_episode``, ``act``, ``learn``,
``learn_explore``, ``greedy``) is trained on a :class:`~airsled.pseudo_episodic.PseudoEpisodic`
environment: at each training step it acts and learns (paper eq. 1-9); at each exploration step
the wrapper calls ``learner.learn_explore`` (Off-PAC, experience replay, or nothing for the base
variants; paper §3.1-3.2). The loop reads like the paper's pseudo-code::

    obs = env.reset(seed)                              # the one set-up
    while steps < budget:
        learner.start_episode(kind)                    # "train" or "test"
        until the episode ends (truncated after train_steps, or terminated):
            a, weight = learner.act(obs)
            obs' = env.step(a);  learner.learn(obs, a, weight, r, obs', terminal)
        learner.start_episode("explore")
        obs = env.reset()                              # the exploration episode runs here
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

from airsled.pseudo_episodic.errors import PseudoEpisodicError
from airsled.pseudo_episodic.wrapper import PseudoEpisodic

if TYPE_CHECKING:
    from airsled.learners import Learner

__all__ = ["train_learner"]

EPISODE_ENDS = ("bootstrap", "terminal")


def train_learner(
    learner: Learner,
    env: PseudoEpisodic,
    total_steps: int,
    *,
    seed: int | None = None,
    learn_from_exploration: bool = True,
    episode_end: str = "bootstrap",
    on_step: Callable[[PseudoEpisodic], None] | None = None,
) -> PseudoEpisodic:
    """Train ``learner`` on ``env`` until ``env.total_steps`` (training and exploration steps
    together) reaches ``total_steps``; returns ``env``, whose counts say what happened.

    ``learn_from_exploration``: pass the exploration transitions to ``learner.learn_explore``
    (False for a condition without exploration updates). ``episode_end``: what the last step
    of a training episode cut by time is to the learner: ``"bootstrap"`` (the state continues,
    v(S') as usual) or ``"terminal"`` (v(S') = 0, the paper's reading of its episodes;
    ``AgentParams.episode_end``). A terminal state of the env is always terminal.
    ``on_step(env)`` is called after every training step and after every ``reset()`` (e.g. to
    evaluate the deployed policy every K steps). The loop starts with ``env.reset(seed=seed)``:
    the set-up on a fresh env, an exploration episode on one that has run before.
    """
    if not isinstance(env, PseudoEpisodic):
        raise PseudoEpisodicError(
            f"train_learner needs a PseudoEpisodic env (airsled.pseudo_episodic), got "
            f"{type(env).__name__}; wrap it first"
        )
    if episode_end not in EPISODE_ENDS:
        raise PseudoEpisodicError(
            f"episode_end must be one of {', '.join(EPISODE_ENDS)}, got {episode_end!r}"
        )
    if total_steps < 0:
        raise PseudoEpisodicError(f"total_steps must be >= 0, got {total_steps}")
    listener = learner.learn_explore if learn_from_exploration else None
    if listener is not None:
        env.add_exploration_listener(listener)
    try:
        obs, info = env.reset(seed=seed)  # the set-up (or, env running, an exploration)
        if on_step is not None:
            on_step(env)
        cut_is_terminal = episode_end == "terminal"
        while env.total_steps < total_steps:
            learner.start_episode(info["episode_kind"])
            while True:
                action, weight = learner.act(obs)
                next_obs, reward, terminated, truncated, info = env.step(action)
                terminal = bool(terminated) or (bool(truncated) and cut_is_terminal)
                learner.learn(obs, action, weight, float(reward), next_obs, terminal)
                obs = next_obs
                if on_step is not None:
                    on_step(env)
                if terminated or truncated or env.total_steps >= total_steps:
                    break
            if env.total_steps >= total_steps:
                break
            if env.will_explore():
                learner.start_episode("explore")
            obs, info = env.reset()
            if on_step is not None:
                on_step(env)
    finally:
        if listener is not None:
            env.remove_exploration_listener(listener)
    return env
