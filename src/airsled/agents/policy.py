"""The linear softmax actor, the linear critic, and the two action-selection modes.

Actor: preferences h(s, b) = theta[b] . phi(s), pi(b|s) = softmax(h) (paper §2.1). With the
state-action features x(s, a) = one-hot(a) (x) phi(s), eq. 3 becomes
    grad ln pi(a|s) = (e_a - pi(.|s)) (x) phi(s),
so ``theta[b] += c * (1[b = a] - pi(b|s)) * phi`` applies ``c * grad ln pi(a|s)``.
Critic: v(s) = w . phi(s), grad v = phi(s).

Dot products of up to :data:`IN_ORDER_MAX` features are summed in order (the air sled's 16, and
every basis of its 2-D state up to order 12, so its results stay the same to the last bit);
longer ones (a Fourier basis of a Gymnasium env's 6-D observation has 4,096 features) are summed
in four interleaved partial sums, which rounds differently and runs about four times faster.
"""

from __future__ import annotations

import math

import numpy as np

from airsled.jit import kernel
from airsled.params import FloatArray

#: the longest feature vector whose dot products are summed in order
IN_ORDER_MAX = 256


@kernel
def dot(a: FloatArray, b: FloatArray) -> float:
    """a . b: in order for up to IN_ORDER_MAX entries, else in four interleaved partial sums."""
    if b.shape[0] <= IN_ORDER_MAX:
        return _dot_in_order(a, b)
    return _dot_interleaved(a, b)


@kernel
def row_dot(m: FloatArray, r: int, b: FloatArray) -> float:
    """m[r] . b, summed as :func:`dot` sums (without making a view of the row)."""
    if b.shape[0] <= IN_ORDER_MAX:
        return _row_dot_in_order(m, r, b)
    return _row_dot_interleaved(m, r, b)


# The two ways of summing are kernels of their own: with both loops in one function LLVM
# compiles the interleaved one about four times slower (4,096 features: 5.1 µs a dot against
# 1.3 µs apart; benchmarks/bench_linear_gym.py), and the in-order one a little slower too.
@kernel
def _dot_in_order(a: FloatArray, b: FloatArray) -> float:
    acc = 0.0
    for i in range(b.shape[0]):
        acc += a[i] * b[i]
    return acc


@kernel
def _dot_interleaved(a: FloatArray, b: FloatArray) -> float:
    n = b.shape[0]
    s0, s1, s2, s3 = 0.0, 0.0, 0.0, 0.0
    m = n - n % 4
    for i in range(0, m, 4):
        s0 += a[i] * b[i]
        s1 += a[i + 1] * b[i + 1]
        s2 += a[i + 2] * b[i + 2]
        s3 += a[i + 3] * b[i + 3]
    for i in range(m, n):
        s0 += a[i] * b[i]
    return (s0 + s1) + (s2 + s3)


@kernel
def _row_dot_in_order(m: FloatArray, r: int, b: FloatArray) -> float:
    acc = 0.0
    for i in range(b.shape[0]):
        acc += m[r, i] * b[i]
    return acc


@kernel
def _row_dot_interleaved(m: FloatArray, r: int, b: FloatArray) -> float:
    n = b.shape[0]
    s0, s1, s2, s3 = 0.0, 0.0, 0.0, 0.0
    k = n - n % 4
    for i in range(0, k, 4):
        s0 += m[r, i] * b[i]
        s1 += m[r, i + 1] * b[i + 1]
        s2 += m[r, i + 2] * b[i + 2]
        s3 += m[r, i + 3] * b[i + 3]
    for i in range(k, n):
        s0 += m[r, i] * b[i]
    return (s0 + s1) + (s2 + s3)


@kernel
def value(w: FloatArray, phi: FloatArray) -> float:
    """v(s, w) = w . phi(s)."""
    return dot(w, phi)


@kernel
def softmax_policy(theta: FloatArray, phi: FloatArray, probs: FloatArray) -> None:
    """pi(.|s) into ``probs``: softmax of the linear preferences (max-shifted for stability)."""
    n_actions, n_feat = theta.shape
    hmax = -math.inf
    for b in range(n_actions):
        h = row_dot(theta, b, phi)
        probs[b] = h
        if h > hmax:
            hmax = h
    total = 0.0
    for b in range(n_actions):
        e = math.exp(probs[b] - hmax)
        probs[b] = e
        total += e
    for b in range(n_actions):
        probs[b] /= total


@kernel
def add_grad_log_pi(
    theta: FloatArray, phi: FloatArray, probs: FloatArray, action: int, scale: float
) -> None:
    """theta += scale * grad ln pi(action|s)   (eq. 3 with one-hot state-action features)."""
    n_actions, n_feat = theta.shape
    for b in range(n_actions):
        coef = scale * ((1.0 if b == action else 0.0) - probs[b])
        if coef != 0.0:
            for i in range(n_feat):
                theta[b, i] += coef * phi[i]


@kernel
def add_scaled(target: FloatArray, vec: FloatArray, scale: float) -> None:
    for i in range(vec.shape[0]):
        target[i] += scale * vec[i]


@kernel
def greedy(probs: FloatArray) -> int:
    """The most probable action; ties go to the lowest index (numpy.argmax's rule)."""
    best = 0
    for b in range(1, probs.shape[0]):
        if probs[b] > probs[best]:
            best = b
    return best


@kernel
def sample(probs: FloatArray, rng: np.random.Generator) -> int:
    """Draw from pi by inverting its CDF with one uniform."""
    u = rng.random()
    acc = 0.0
    last = probs.shape[0] - 1
    for b in range(last):
        acc += probs[b]
        if u < acc:
            return b
    return last


@kernel
def select_action(
    probs: FloatArray,
    deterministic: int,
    epsilon: float,
    mixture_ratio: int,
    rng: np.random.Generator,
) -> tuple[int, float]:
    """Choose an action and return (action, actor weight) per paper §4.2.

    stochastic: A ~ pi, weight 1.
    deterministic epsilon-greedy: with probability 1 - epsilon the greedy action, else uniform over
    all actions; the actor update is weighted by pi(A|S) / pi_b(A|S) (eq. 12) with pi_b = 1 for a
    greedy pick and 1/n for a random pick as the paper states it, or, with ``mixture_ratio``, the
    exact epsilon-greedy probability (1 - epsilon) 1[A = greedy] + epsilon / n.
    """
    n = probs.shape[0]
    if deterministic == 0:
        return sample(probs, rng), 1.0
    g = greedy(probs)
    if rng.random() < epsilon:
        a = min(int(rng.random() * n), n - 1)
        pib = 1.0 / n
    else:
        a = g
        pib = 1.0
    if mixture_ratio == 1:
        pib = epsilon / n + ((1.0 - epsilon) if a == g else 0.0)
    return a, probs[a] / pib
