"""The compiled face of a learner: generic kernels that each learner implements for its own
parameter type, and the one record that carries a learner through the scheme.

A compiled learner is two named tuples, its *parameters* (scalars: rates, codes) and its
*arrays* (weights, traces, scratch). Its file implements the generic kernels below for its
parameter type with :func:`implements`; numba then picks the implementation by type when it
compiles a caller, so one scheme kernel (:func:`airsled.scheme.episode_kernel`) serves every
learner, and every specialisation is cached on disk like any other kernel. An exploration-episode
update (the paper's variants: none, Off-PAC, ER) and an exploration policy (paper §3.1's
alternating halves) are chosen the same way, by the type of their own parameters.

The generic kernels, with the argument names an implementation must use:

learner (dispatched on ``params``)
    start_train(params, arrays)                            before a training episode
    act(params, arrays, obs, rng) -> (action, weight)       a training step's action, eq. 12 weight
    learn(params, arrays, obs, action, weight, reward, obs_next, terminal, rng) -> clipped
    greedy(params, arrays, obs) -> action                   the deployed policy (Fig. 6)
    learn_off_policy(params, arrays, obs, action, behaviour_prob, reward, obs_next, terminal)
    learn_replayed(params, arrays, transitions, actions, rows, n)  ER's replayed quadruples
exploration-episode update (dispatched on ``update``)
    on_train_step(update, memory, params, arrays, obs, action, reward, obs_next)
    on_explore_step(update, memory, params, arrays, obs, action, behaviour_prob, reward,
                    obs_next, terminal, rng)
exploration policy (dispatched on ``policy``)
    explore_action(policy, obs, episode, rng) -> (action, behaviour_prob, safety_override)

``act`` leaves phi(S) and pi(.|S) in the learner's scratch for the ``learn`` of the same step
(a learner checks that ``obs`` is the one it acted on). ``learn`` returns a count of clipped
updates (PPO's clip, 0 for the others). ``memory`` is the scheme's memory of recent training
transitions (:class:`Memory`; ER fills and replays it).

:class:`LearnerRecord` bundles params, arrays, update, memory and the learner's random
generator into one object: a single cheap argument for the per-step calls from Python (a numpy
``Generator`` passed on its own costs tens of microseconds a call).
"""

from __future__ import annotations

import inspect
from collections.abc import Callable, Sequence
from typing import Any, Literal, NamedTuple, TypeVar

import numpy as np
from numba.core import types
from numba.experimental import structref
from numba.extending import overload

from airsled.jit import kernel
from airsled.params import FloatArray, IntArray, ObsArray

__all__ = [
    "LearnerRecord",
    "Memory",
    "act",
    "explore_action",
    "greedy",
    "implements",
    "learn",
    "learn_off_policy",
    "learn_replayed",
    "new_memory",
    "new_record",
    "on_explore_step",
    "on_train_step",
    "record_act",
    "record_explore_action",
    "record_greedy",
    "record_learn",
    "record_learn_explore",
    "record_learn_off_policy",
    "record_start_train",
    "same_observation",
    "start_train",
]


#: a kernel that implements a generic kernel (its type is kept)
Impl = TypeVar("Impl", bound=Callable[..., object])


def _generic(name: str, doc: str, args: str) -> Callable[..., Any]:
    params = [inspect.Parameter(a, inspect.Parameter.POSITIONAL_OR_KEYWORD) for a in args.split()]

    def stub(*a: Any) -> Any:
        raise TypeError(
            f"{name} is a compiled generic kernel: call it from a kernel, on a type that "
            "implements it (airsled.learners.kernels.implements)"
        )

    stub.__name__ = stub.__qualname__ = name
    stub.__doc__ = doc
    stub.__signature__ = inspect.Signature(params)  # type: ignore[attr-defined]
    return stub


start_train: Callable[..., None] = _generic(
    "start_train", "Before a training episode (clear traces).", "params arrays"
)
act: Callable[..., tuple[int, float]] = _generic(
    "act", "(action, actor weight) of a training step.", "params arrays obs rng"
)
learn: Callable[..., int] = _generic(
    "learn",
    "One training-step update; returns the number of clipped updates.",
    "params arrays obs action weight reward obs_next terminal rng",
)
greedy: Callable[..., int] = _generic(
    "greedy", "The greedy action (the control test).", "params arrays obs"
)
learn_off_policy: Callable[..., None] = _generic(
    "learn_off_policy",
    "One update on an exploration transition of behaviour probability b(A|S).",
    "params arrays obs action behaviour_prob reward obs_next terminal",
)
learn_replayed: Callable[..., None] = _generic(
    "learn_replayed",
    "One update on each replayed training quadruple (S, A, R, S') of the memory's rows "
    "``rows[:n]``, in order (one call for all of a step's draws, so that the loop over them "
    "compiles into one function).",
    "params arrays transitions actions rows n",
)
on_train_step: Callable[..., None] = _generic(
    "on_train_step",
    "The exploration-episode update's part of a training step (ER: store the quadruple).",
    "update memory params arrays obs action reward obs_next",
)
on_explore_step: Callable[..., None] = _generic(
    "on_explore_step",
    "The exploration-episode update of one exploration step.",
    "update memory params arrays obs action behaviour_prob reward obs_next terminal rng",
)
explore_action: Callable[..., tuple[int, float, int]] = _generic(
    "explore_action",
    "(action, b(A|S), safety override) of an exploration step of episode ``episode``.",
    "policy obs episode rng",
)


def implements(generic: Callable[..., object], params_class: type) -> Callable[[Impl], Impl]:
    """Register ``generic``'s implementation for arguments whose first parameter is an instance
    of the named tuple ``params_class``. Two forms, with the generic's argument names:

    * a plain function, **inlined** where the generic is called: keep it one straight block
      that takes the arrays out of the named tuples and calls a ``@kernel`` that takes them one
      by one (fast: a named tuple of arrays passed through a call costs about 0.2 µs, a third
      of a step; the built-in learners are written so)::

          @implements(kernels.act, MyParams)
          def my_act(params, arrays, obs, rng):
              return my_act_step(arrays.w, arrays.phi, obs, params.epsilon, rng)

    * a ``@kernel``, called as it is (simplest; any body)::

          @implements(kernels.act, MyParams)
          @kernel
          def my_act(params, arrays, obs, rng): ...
    """

    def register(impl: Impl) -> Impl:
        inline: Literal["never", "always"] = "never" if hasattr(impl, "py_func") else "always"
        py_func = getattr(impl, "py_func", impl)
        wanted = list(inspect.signature(generic).parameters)
        if list(inspect.signature(py_func).parameters) != wanted:
            raise TypeError(
                f"{py_func.__name__} must take ({', '.join(wanted)}) to implement "
                f"{generic.__name__}"
            )

        def typing(*args: Any) -> Any:
            if getattr(args[0], "instance_class", None) is params_class:
                return py_func
            return None

        # numba wants the typing function's signature to be the implementation's, annotations
        # included (the names are the generic's: checked above)
        typing.__signature__ = inspect.signature(py_func)  # type: ignore[attr-defined]
        overload(generic, inline=inline)(typing)
        return impl

    return register


# ------------------------------------------------------------------------ memory
class Memory(NamedTuple):
    """The scheme's memory of recent training transitions, a ring buffer (paper §3.2): each row
    of ``transitions`` is (S, S', R) flattened (for the air sled x, v, x', v', R), ``actions``
    the actions, ``meta`` [count, next position]. ER stores into it and replays from it."""

    transitions: FloatArray
    actions: IntArray
    meta: IntArray


def new_memory(capacity: int, obs_dim: int) -> Memory:
    return Memory(
        np.zeros((capacity, 2 * obs_dim + 1), dtype=np.float64),
        np.zeros(capacity, dtype=np.int64),
        np.zeros(2, dtype=np.int64),
    )


@kernel
def same_observation(a: ObsArray, b: ObsArray) -> bool:
    """Whether two observations are equal element by element (NaN equals nothing)."""
    for j in range(a.shape[0]):  # noqa: SIM110 (an explicit loop compiles to the tightest code)
        if a[j] != b[j]:
            return False
    return True


# ------------------------------------------------------------------------ the record
# The compiled episode (airsled.scheme.episode_kernel) unpacks the record once and calls the
# generic kernels; the per-step calls from Python go through the ``record_*`` kernels below,
# which unpack it and call the same generic kernels in the same order.
@structref.register
class LearnerRecordType(types.StructRef):
    def preprocess_fields(
        self, fields: Sequence[tuple[str, types.Type]]
    ) -> tuple[tuple[str, types.Type], ...]:
        return tuple((name, types.unliteral(t)) for name, t in fields)  # type: ignore[no-untyped-call]


class LearnerRecord(structref.StructRefProxy):
    """One compiled learner: ``params``, ``arrays``, its exploration-episode ``update``, the
    scheme's ``memory`` and its random generator ``rng``, as one numba object."""

    # the fields :func:`structref.define_proxy` makes properties of (for the type checker only)
    params: tuple[object, ...]  # the learner's parameters (a named tuple)
    arrays: tuple[object, ...]  # its arrays (a named tuple)
    update: tuple[object, ...]  # the exploration-episode update's parameters (a named tuple)
    memory: Memory
    rng: np.random.Generator


structref.define_proxy(  # type: ignore[no-untyped-call]
    LearnerRecord, LearnerRecordType, ["params", "arrays", "update", "memory", "rng"]
)


@kernel
def new_record(
    params: tuple[object, ...],
    arrays: tuple[object, ...],
    update: tuple[object, ...],
    memory: Memory,
    rng: np.random.Generator,
) -> LearnerRecord:
    """The record of a learner (the arrays are shared, not copied)."""
    return LearnerRecord(params, arrays, update, memory, rng)  # type: ignore[no-untyped-call]


@kernel
def record_start_train(rec: LearnerRecord) -> None:
    start_train(rec.params, rec.arrays)


@kernel
def record_act(rec: LearnerRecord, obs: ObsArray) -> tuple[int, float]:
    return act(rec.params, rec.arrays, obs, rec.rng)


@kernel
def record_learn(
    rec: LearnerRecord,
    obs: ObsArray,
    action: int,
    weight: float,
    reward: float,
    obs_next: ObsArray,
    terminal: bool,
) -> int:
    """A training step's learning: the learner's update, then the exploration-episode update's
    part of it (ER stores the quadruple). Returns the clipped updates."""
    params, arrays = rec.params, rec.arrays
    clipped = learn(params, arrays, obs, action, weight, reward, obs_next, terminal, rec.rng)
    on_train_step(rec.update, rec.memory, params, arrays, obs, action, reward, obs_next)
    return clipped


@kernel
def record_learn_explore(
    rec: LearnerRecord,
    obs: ObsArray,
    action: int,
    behaviour_prob: float,
    reward: float,
    obs_next: ObsArray,
    terminal: bool,
) -> None:
    on_explore_step(
        rec.update, rec.memory, rec.params, rec.arrays, obs, action, behaviour_prob, reward,
        obs_next, terminal, rec.rng,
    )  # fmt: skip


@kernel
def record_learn_off_policy(
    rec: LearnerRecord,
    obs: ObsArray,
    action: int,
    behaviour_prob: float,
    reward: float,
    obs_next: ObsArray,
    terminal: bool,
) -> None:
    """An off-policy update on a step of another behaviour policy (*plan*'s training steps)."""
    learn_off_policy(
        rec.params, rec.arrays, obs, action, behaviour_prob, reward, obs_next, terminal
    )


@kernel
def record_greedy(rec: LearnerRecord, obs: ObsArray) -> int:
    return greedy(rec.params, rec.arrays, obs)


@kernel
def record_explore_action(
    policy: tuple[object, ...], rec: LearnerRecord, obs: ObsArray, episode: int
) -> tuple[int, float, int]:
    """An exploration step's action, drawn from the learner's own stream (as Algorithm 1 draws
    every random choice of the agent from one stream)."""
    return explore_action(policy, obs, episode, rec.rng)
