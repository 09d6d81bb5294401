"""The optimal controller's numbers that docs/optimal.md quotes: solve time, grid convergence,
the verification gap, and the ceiling under the paper's thrust noise.

    python benchmarks/bench_optimal.py            # grids 121 ... 481, 10 noisy seeds
    python benchmarks/bench_optimal.py --quick    # grids 121 and 241, 3 noisy seeds

Prints markdown tables. The DP is noise-free; the last table runs its policy on the ``ideal``
SimulatedRig with the default triangular thrust noise to show that the noise does not move the
ceiling beyond the grid error.
"""

from __future__ import annotations

import argparse
import os
import time

import numba as nb
import numpy as np

from airsled.experiments import optimal
from airsled.params import RigProfile
from airsled.rig import SimulatedRig, kernels


def noisy_control_test(policy: optimal.OptimalPolicy, x0: float, seed: int) -> float:
    """The greedy DP policy on the noisy ideal rig: the control-test reward from rest at x0."""
    profile = policy.profile
    rig = SimulatedRig(profile, rng=np.random.default_rng(seed), start_x=x0)
    p = profile.kernel_params()
    x, v = rig.observe()
    total = 0.0
    for t in range(optimal.CONTROL_TEST_STEPS):
        x, v = rig.step(policy.action(x, v, t))
        total += kernels.reward(p, x)
    return total


@nb.njit(cache=True)
def _open_loop_return(p, x0, actions):
    x, v, total = x0, 0.0, 0.0
    for a in actions:
        x, v = optimal._successor(p, x, v, a)
        total += kernels.reward(p, x)
    return total


@nb.njit(cache=True)
def _local_search(p, x0, actions, window):
    """Best return after greedy single- and paired-action changes to the first ``window`` steps.

    A local check that the DP's trajectory is not beaten by a nearby action sequence.
    """
    best = _open_loop_return(p, x0, actions)
    improved = True
    while improved:
        improved = False
        for k in range(window - 1):
            for a in range(p.n_actions):
                for b in range(p.n_actions):
                    old_a, old_b = actions[k], actions[k + 1]
                    actions[k], actions[k + 1] = a, b
                    r = _open_loop_return(p, x0, actions)
                    if r > best + 1e-12:
                        best, improved = r, True
                    else:
                        actions[k], actions[k + 1] = old_a, old_b
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="two grids and three seeds")
    args = parser.parse_args()
    grids = (121, 241) if args.quick else (121, 181, 241, 361, 481)
    seeds = range(3) if args.quick else range(10)

    start = time.perf_counter()
    optimal.solve(nx=5, nv=5, horizon=2)
    compile_s = time.perf_counter() - start
    print(f"numba threads: {os.environ.get('NUMBA_NUM_THREADS', 'all cores')}; "
          f"first call (compile or cache load): {compile_s:.2f} s\n")  # fmt: skip

    print("| grid nx × nv | solve (s) | from 0.2 | from 1.0 | combined | "
          "gap 0.2 | gap 1.0 | settling 0.2 / 1.0 (s) |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|")
    policies = {}
    for n in grids:
        policy = optimal.solve(nx=n, nv=n)
        c = optimal.control_test_ceiling(policy=policy)
        print(
            f"| {n} × {n} | {c['solve_seconds']:.2f} | {c['reward_0.2']:.5f} | "
            f"{c['reward_1.0']:.5f} | {c['combined']:.5f} | {c['gap_0.2']:+.5f} | "
            f"{c['gap_1.0']:+.5f} | {c['settling_s_0.2']:.2f} / {c['settling_s_1.0']:.2f} |"
        )
        if n == optimal.DEFAULT_NX:
            policies[n] = policy
        del policy

    policy = policies[optimal.DEFAULT_NX]
    noise_free = optimal.control_test_ceiling(policy=policy)
    print("\nLocal search (pairs of actions in the first 120 steps, default grid):\n")
    for x0 in optimal.CONTROL_TEST_STARTS:
        run = optimal.simulate(policy, x0=x0)
        best = _local_search(policy.kernel_params, x0, run.actions.copy(), 120)
        print(f"- from {x0}: DP {run.total_reward:.6f}, improvement {best - run.total_reward:.1e}")

    print(f"\nThrust noise ({RigProfile().thrust_noise}, default grid, seeds {list(seeds)}):\n")
    print("| start | noise-free | noisy mean | noisy std | noisy min |")
    print("|---|---|---|---|---|")
    for x0 in optimal.CONTROL_TEST_STARTS:
        runs = np.array([noisy_control_test(policy, x0, s) for s in seeds])
        print(
            f"| {x0} | {noise_free[f'reward_{x0}']:.5f} | {runs.mean():.5f} | "
            f"{runs.std():.1e} | {runs.min():.5f} |"
        )


if __name__ == "__main__":
    main()
