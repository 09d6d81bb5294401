"""What the pseudo-episodic scheme (paper Algorithm 1) needs of a learner, and the Python face of
a compiled one.

:class:`Learner` is the interface any learner meets (a Python class of one's own, an adapter to
another library): the scheme calls ``start_episode`` before each episode, ``act`` and ``learn``
at each step of a training episode and ``learn_explore`` at each step of an exploration episode,
``greedy`` for the control test, ``get_state``/``set_state`` for checkpoints. Observations are
1-D float arrays (the air sled's is (x, v)); actions are ints for a ``Discrete`` action space.

:class:`CompiledLearner` is that interface over the compiled kernels of
:mod:`airsled.learners.kernels`: the built-in learners are compiled ones, so that the scheme can
run a whole episode in one compiled call on a simulated rig (:func:`airsled.scheme.episode_kernel`)
and call the same kernels step by step from Python on a physical one.
"""

from __future__ import annotations

import types
from typing import Any, Protocol, runtime_checkable

import numpy as np

from airsled.learners import kernels as lk
from airsled.learners.registry import LearnerSpec, make_exploration_update

__all__ = ["CompiledLearner", "Learner", "LearnerSpec"]

KINDS = ("train", "test", "explore")


@runtime_checkable
class Learner(Protocol):
    """A learner the pseudo-episodic scheme trains. It owns its random generator."""

    def start_episode(self, kind: str) -> None:
        """``kind`` is "train", "test" or "explore" (e.g. clear traces before training)."""

    def act(self, obs: np.ndarray) -> tuple[Any, float]:
        """A training step's action and its actor weight: 1.0 when sampled from pi, the eq. 12
        ratio pi/pi_b under deterministic ε-greedy selection."""

    def learn(
        self,
        obs: np.ndarray,
        action: Any,
        weight: float,
        reward: float,
        next_obs: np.ndarray,
        terminal: bool,
    ) -> Any:
        """One training-step update (A2C eq. 1-4, A2C(λ) eq. 5-8, PPO eq. 5-9, ...)."""

    def learn_explore(
        self,
        obs: np.ndarray,
        action: Any,
        behaviour_prob: float,
        reward: float,
        next_obs: np.ndarray,
        terminal: bool,
    ) -> None:
        """One exploration-step update: Off-PAC, ER (store and replay) or nothing (base)."""

    def greedy(self, obs: np.ndarray) -> Any:
        """The deployed policy's action (the control test, Fig. 6)."""

    def get_state(self) -> dict[str, Any]:
        """Everything needed to continue bit for bit (checkpoints)."""

    def set_state(self, state: dict[str, Any]) -> None: ...

    def weights(self) -> dict[str, np.ndarray]:
        """The learned weights, by name (written to weights/*.npz)."""


class CompiledLearner:
    """A :class:`Learner` whose steps are the compiled kernels of its parameter type.

    ``params``/``arrays``: the learner's named tuples; ``persistent``: the names of the arrays a
    checkpoint keeps; ``weights``: the names of the learned weights. The exploration-episode
    update of ``spec.variant`` and the scheme's memory are built here, and all of it is bundled
    into one :class:`~airsled.learners.kernels.LearnerRecord`."""

    compiled = True

    def __init__(
        self,
        spec: LearnerSpec,
        params: Any,
        arrays: Any,
        persistent: tuple[str, ...],
        weights: tuple[str, ...],
    ) -> None:
        self.spec = spec
        self.params = params
        self.arrays = arrays
        self.update = make_exploration_update(spec.variant, spec)
        capacity = spec.scheme.replay_episodes * spec.scheme.train_steps
        self.memory = lk.new_memory(capacity, spec.obs_dim)
        self.rng = spec.rng
        self.record = lk.new_record(params, arrays, self.update, self.memory, self.rng)
        self._persistent = persistent
        self._weights = weights

    # ---------------------------------------------------------------- the interface
    def start_episode(self, kind: str) -> None:
        if kind not in KINDS:
            raise ValueError(f"kind must be one of {', '.join(KINDS)}, got {kind!r}")
        if kind != "explore":
            lk.record_start_train(self.record)

    def act(self, obs: np.ndarray) -> tuple[int, float]:
        a, weight = lk.record_act(self.record, _f64(obs))
        return int(a), float(weight)

    def learn(
        self,
        obs: np.ndarray,
        action: int,
        weight: float,
        reward: float,
        next_obs: np.ndarray,
        terminal: bool,
    ) -> int:
        """Returns the number of clipped updates (PPO; 0 otherwise)."""
        return int(
            lk.record_learn(
                self.record, _f64(obs), int(action), float(weight), float(reward),
                _f64(next_obs), bool(terminal),
            )
        )  # fmt: skip

    def learn_explore(
        self,
        obs: np.ndarray,
        action: int,
        behaviour_prob: float,
        reward: float,
        next_obs: np.ndarray,
        terminal: bool,
    ) -> None:
        lk.record_learn_explore(
            self.record, _f64(obs), int(action), float(behaviour_prob), float(reward),
            _f64(next_obs), bool(terminal),
        )  # fmt: skip

    def learn_off_policy(
        self,
        obs: np.ndarray,
        action: Any,
        behaviour_prob: float,
        reward: float,
        next_obs: np.ndarray,
        terminal: bool,
    ) -> None:
        """The learner's off-policy update on a step another policy chose with probability
        ``behaviour_prob`` (a planned controller's: 1); learners that implement
        ``learn_off_policy`` (the Off-PAC variant's kernel)."""
        lk.record_learn_off_policy(
            self.record, _f64(obs), int(action), float(behaviour_prob), float(reward),
            _f64(next_obs), bool(terminal),
        )  # fmt: skip

    def greedy(self, obs: np.ndarray) -> int:
        return int(lk.record_greedy(self.record, _f64(obs)))

    # ---------------------------------------------------------------- state
    @property
    def state(self) -> types.SimpleNamespace:
        """Every array of the learner and of the scheme's memory, by name (shared, not
        copied): ``state.theta``, ``state.transitions``, ..."""
        return types.SimpleNamespace(**self.arrays._asdict(), **self.memory._asdict())

    def _saved_arrays(self) -> dict[str, np.ndarray]:
        out = {name: getattr(self.arrays, name) for name in self._persistent}
        out.update(self.memory._asdict())
        return out

    def get_state(self) -> dict[str, Any]:
        return {
            "arrays": {k: v.copy() for k, v in self._saved_arrays().items()},
            "rng": self.rng.bit_generator.state,
        }

    def set_state(self, state: dict[str, Any]) -> None:
        self.load_arrays(state["arrays"])
        self.rng.bit_generator.state = state["rng"]

    def load_arrays(self, arrays: dict[str, np.ndarray]) -> None:
        """Set the saved arrays in place; a missing one or one of another shape is refused."""
        targets = self._saved_arrays()
        for name, target in targets.items():
            if name not in arrays:
                raise KeyError(f"the saved learner has no array {name}")
            if arrays[name].shape != target.shape:
                raise ValueError(
                    f"saved array {name} has shape {arrays[name].shape}, expected {target.shape}"
                )
        for name, target in targets.items():
            target[...] = arrays[name]
        self._forget_scratch()

    def _forget_scratch(self) -> None:
        """Mark the scratch as holding no observation's features (the weights changed)."""
        for name in ("acted_on", "next_of"):
            marker = getattr(self.arrays, name, None)
            if marker is not None:
                marker[:] = np.nan

    def weights(self) -> dict[str, np.ndarray]:
        return {name: getattr(self.arrays, name).copy() for name in self._weights}

    def weight_shapes(self) -> dict[str, tuple[int, ...]]:
        return {name: getattr(self.arrays, name).shape for name in self._weights}

    def set_weights(self, weights: dict[str, np.ndarray]) -> None:
        """Load learned weights (a weights/*.npz of a run directory) for the control test: the
        ones of this learner's weights that ``weights`` holds (the others are left as they
        are)."""
        for name in self._weights:
            if name not in weights:
                continue
            target = getattr(self.arrays, name)
            if weights[name].shape != target.shape:
                raise ValueError(
                    f"weights {name} have shape {weights[name].shape}, expected {target.shape}"
                )
            target[...] = weights[name]
        self._forget_scratch()


def _f64(obs: Any) -> np.ndarray:
    """An observation as the kernels take it: a float array as it comes (a Gymnasium env's
    float32 too: the kernels compute in float64 either way), anything else as float64."""
    if isinstance(obs, np.ndarray) and obs.dtype.kind == "f" and obs.ndim == 1:
        return obs
    return np.asarray(obs, dtype=np.float64)
