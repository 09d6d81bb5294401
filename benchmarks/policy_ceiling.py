"""How good can the learners' policy class be on the control test? (docs/tuning.md)

The learners' greedy policy is argmax_a θ_a·φ(s), φ the Fourier basis of order k. This asks
whether that class can come near the optimal controller (:mod:`airsled.experiments.optimal`),
or whether its representation alone keeps the learned controllers from the issue's target
(a median of -5.6 against the optimum's -5.16). No learning, no Algorithm 1: it is a bound on
the class, not a learner.

1. Label states by the optimal policy's action (finite-horizon DP with 400 steps left): the
   states of optimal trajectories from 30 starts on the track, and 6000 uniform states.
2. Fit θ by multinomial logistic regression (scipy's L-BFGS; the greedy policy of a softmax is
   its argmax, so a classifier is the policy).
3. Refine θ by a (1+1) evolution strategy on the control test's combined reward itself.
4. Score the results on the control test (its own noise stream) and on 10 other thrust-noise
   streams (the median): step 3 optimises on the first, the second says how much that overfits.

    python benchmarks/policy_ceiling.py                 # orders 3, 5, 7
    python benchmarks/policy_ceiling.py --orders 3 --iters 1000
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--orders", type=int, nargs="+", default=[3, 5, 7])
    ap.add_argument("--iters", type=int, default=3000, help="evolution-strategy steps")
    ap.add_argument("--json", help="also write the figures to this JSON file")
    a = ap.parse_args()

    from scipy.optimize import minimize

    from airsled.experiments.control import CONTROL_STARTS
    from airsled.experiments.optimal import control_test_ceiling, simulate, solve
    from airsled.features import fourier_basis
    from airsled.params import RigProfile
    from airsled.scheme import run_control_test

    profile = RigProfile()
    n_actions = profile.n_actions
    ceiling = control_test_ceiling(profile)["combined"]
    policy = solve(profile, horizon=800)  # at t = 0 of 800 steps, 800 steps remain: >= 400
    rng = np.random.default_rng(0)
    states, labels = [], []
    for x0 in np.linspace(0.02, 1.18, 30):
        run = simulate(policy, x0=float(x0), steps=400, t0=0)
        states += list(zip(run.x[:-1], run.v[:-1], strict=True))
        labels += list(run.actions)
    for _ in range(6000):
        x, v = rng.uniform(0.0, profile.track_length), rng.uniform(-profile.v_max, profile.v_max)
        states.append((x, v))
        labels.append(policy.action(x, v, 0))
    states_a, labels_a = np.array(states), np.array(labels)

    def control(theta: np.ndarray, order: int, seed: int = 0) -> float:
        return sum(
            run_control_test(theta, profile, x0=x0, seed=seed, order=order)[0]
            for x0 in CONTROL_STARTS
        )

    def fit(order: int, l2: float = 1e-5) -> tuple[np.ndarray, float]:
        phi = fourier_basis(states_a, order, profile)
        n, f = phi.shape
        onehot = np.eye(n_actions)[labels_a]

        def loss(w: np.ndarray) -> tuple[float, np.ndarray]:
            theta = w.reshape(n_actions, f)
            z = phi @ theta.T
            z -= z.max(axis=1, keepdims=True)
            logp = z - np.log(np.exp(z).sum(axis=1, keepdims=True))
            grad = ((np.exp(logp) - onehot).T @ phi) / n + 2 * l2 * theta
            return -(onehot * logp).sum() / n + l2 * (w**2).sum(), grad.ravel()

        w = minimize(loss, np.zeros(n_actions * f), jac=True, method="L-BFGS-B").x
        theta = w.reshape(n_actions, f)
        return theta, float(((phi @ theta.T).argmax(axis=1) == labels_a).mean())

    def refine(theta: np.ndarray, order: int) -> np.ndarray:
        best, sigma = control(theta, order), 0.1 * float(np.abs(theta).mean())
        for _ in range(a.iters):
            candidate = theta + rng.normal(0.0, sigma, theta.shape)
            value = control(candidate, order)
            if value > best:
                theta, best, sigma = candidate, value, sigma * 1.5
            else:
                sigma = max(sigma * 0.95**0.25, 1e-4)
        return theta

    res: dict = {"ceiling": ceiling, "orders": {}}
    print(f"optimal controller: {ceiling:.3f} (control test, combined)")
    for order in a.orders:
        t = time.perf_counter()
        cloned, accuracy = fit(order)
        refined = refine(cloned, order)
        row = {
            "accuracy": accuracy,
            "cloned": control(cloned, order),
            "refined": control(refined, order),
            "refined_other_noise_median": float(
                np.median([control(refined, order, seed) for seed in range(1, 11)])
            ),
            "seconds": time.perf_counter() - t,
        }
        res["orders"][order] = row
        print(
            f"order {order}: cloned {row['cloned']:.3f} ({100 * accuracy:.0f} % of the optimal "
            f"actions), refined {row['refined']:.3f}, refined on 10 other noise streams "
            f"{row['refined_other_noise_median']:.3f} (median), {row['seconds']:.0f} s",
            flush=True,
        )
    if a.json:
        Path(a.json).write_text(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()
