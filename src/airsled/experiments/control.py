"""The paper's control test (§5, Fig. 6) on the learned policies of a run directory.

Each run's final actor is run greedily, without learning, for 400 steps (20 s) from rest at
x = 0.2 m and x = 1.0 m (target ± 0.4 m) on the run's own rig model. A variant's reported
policy is its best seed: the one with the highest combined control-test reward (the paper shows
"the random seed of best performance" without naming the criterion; docs/algorithms.md).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from airsled.config import RunConfig
from airsled.experiments import rundir
from airsled.experiments.runner import RunSpec, grid
from airsled.io import atomic_write_text
from airsled.learners.registry import EXPLORATION_UPDATES, make_deployed, make_learner
from airsled.metrics import settling_time, variant_label
from airsled.params import RigProfile
from airsled.scheme import observation_box, run_control_test, run_greedy

CONTROL_STARTS = (0.2, 1.0)  # m, paper §5 (Fig. 6: ± 0.4 m from the target)
CONTROL_STEPS = 400  # 20 s at 20 Hz, paper §5
CONTROL_SEED = 0  # the rig-noise stream of every control test


def learner_of(config: RunConfig, spec: RunSpec, weights: dict[str, Any]) -> Any:
    """The learner of ``spec`` in a grid of ``config``, holding ``weights`` (those given of its
    weights: an actor's theta alone is enough for the greedy policy)."""
    low, high = observation_box(config.rig)
    learner = make_learner(
        spec.algo,
        spec.variant,
        config.selection,
        low=low,
        high=high,
        n_actions=config.rig.n_actions,
        rng=np.random.default_rng(CONTROL_SEED),
        agent=config.agent,
        scheme=config.scheme,
        params=config.learner_params(spec.algo),
    )
    learner.set_weights(weights)
    return learner


def control_test_policy(
    policy: Any,
    profile: RigProfile,
    order: int = 3,
    steps: int = CONTROL_STEPS,
    feature_clip: bool = True,
) -> dict[str, Any]:
    """Both starts of the control test for one policy (a learner, or an actor-critic's actor
    theta); rewards, combined, settling times. ``order`` and ``feature_clip`` (the learner's
    AgentParams.feature_clip == "clip") describe a theta's basis."""
    result: dict[str, Any] = {}
    combined = 0.0
    for x0 in CONTROL_STARTS:
        if hasattr(policy, "rollout"):  # a model-based run's deployed controller
            total, xs = policy.rollout(profile, x0, CONTROL_SEED, steps)
            result[f"x0={x0:.1f}"] = {
                "reward": total,
                "settling_time": settling_time(xs, profile.target, profile.dt),
                "x": xs.tolist(),
            }
            combined += total
            continue
        if hasattr(policy, "greedy"):
            total, traj = run_greedy(policy, profile, x0, steps, CONTROL_SEED)
        else:
            total, traj = run_control_test(
                policy,
                profile,
                x0=x0,
                steps=steps,
                seed=CONTROL_SEED,
                order=order,
                feature_clip=feature_clip,
            )
        xs = traj[:, 5]
        result[f"x0={x0:.1f}"] = {
            "reward": total,
            "settling_time": settling_time(xs, profile.target, profile.dt),
            "x": xs.tolist(),
        }
        combined += total
    result["combined"] = combined
    return result


def control_test_runs(
    config: RunConfig,
    weights: dict[RunSpec, dict[str, Any]],
    steps: int = CONTROL_STEPS,
    on_policy: Callable[[RunSpec], None] | None = None,
    plans: dict[RunSpec, Any] | None = None,
) -> dict[tuple[str, str], dict[str, Any]]:
    """Per (algo, variant): every seed's control test and the best seed's. ``on_policy(spec)``
    is called after each run's policy is tested (progress). ``plans``: what a model-based run
    deploys (its registry entry's ``deployed``: *plan*'s controller), tested instead of its
    learner where it is not None."""
    out: dict[tuple[str, str], dict[str, Any]] = {}
    for spec, w in weights.items():
        policy = (plans or {}).get(spec)
        if policy is None:
            policy = learner_of(config, spec, w)
        res = control_test_policy(policy, config.rig, steps=steps)
        entry = out.setdefault((spec.algo, spec.variant), {"seeds": {}})
        entry["seeds"][spec.seed] = res
        if on_policy is not None:
            on_policy(spec)
    for entry in out.values():
        best = max(entry["seeds"], key=lambda s: entry["seeds"][s]["combined"])
        entry["best_seed"] = best
        entry["best"] = entry["seeds"][best]
    return out


def format_control_table(results: dict[tuple[str, str], dict[str, Any]]) -> str:
    lines = [
        f"{'Algorithm':<18} {'best seed':>9} {'x0=0.2':>9} {'x0=1.0':>9} {'combined':>9} "
        f"{'settle 0.2':>10} {'settle 1.0':>10}"
    ]
    for (algo, variant), entry in results.items():
        b = entry["best"]

        def st(key: str, b: dict = b) -> str:
            t = b[key]["settling_time"]
            return "–" if t is None else f"{t:.2f} s"

        lines.append(
            f"{variant_label(algo, variant):<18} {entry['best_seed']:>9} "
            f"{b['x0=0.2']['reward']:>9.2f} {b['x0=1.0']['reward']:>9.2f} {b['combined']:>9.2f} "
            f"{st('x0=0.2'):>10} {st('x0=1.0'):>10}"
        )
    return "\n".join(lines)


def control_test_dir(
    run_dir: Path,
    steps: int = CONTROL_STEPS,
    on_policy: Callable[[RunSpec], None] | None = None,
) -> dict[str, Any]:
    """Run the control test on a run directory; writes control_test.json and the figure.
    ``on_policy`` as in :func:`control_test_runs` (there are ``len(grid(config))`` calls)."""
    from airsled.experiments.figures import plot_control_test

    config = rundir.read_config(run_dir)
    weights = {
        spec: rundir.load_weights(run_dir, spec, learner_of(config, spec, {}).weight_shapes())
        for spec in grid(config)
    }
    plans = {
        spec: make_deployed(spec.variant, config.rig, rundir.load_plan(run_dir, spec))
        for spec in grid(config)
        if getattr(EXPLORATION_UPDATES.get(spec.variant), "deployed", None)
    }
    results = control_test_runs(config, weights, steps, on_policy, plans)
    doc = {
        f"{a}/{v}": {
            "best_seed": e["best_seed"],
            "seeds": {
                str(s): {
                    k: (
                        r[k]
                        if k == "combined"
                        else {kk: vv for kk, vv in r[k].items() if kk != "x"}
                    )
                    for k in r
                }
                for s, r in e["seeds"].items()
            },
        }
        for (a, v), e in results.items()
    }
    atomic_write_text(run_dir / "control_test.json", json.dumps(doc, indent=1))
    panels = {
        key: {
            start: {
                "x": e["best"][start]["x"],
                "reward": e["best"][start]["reward"],
                "settling_time": e["best"][start]["settling_time"],
            }
            for start in ("x0=0.2", "x0=1.0")
        }
        for key, e in results.items()
    }
    fig = plot_control_test(
        panels, run_dir / "figures" / "control_test.png", target=config.rig.target, dt=config.rig.dt
    )
    return {"results": results, "table": format_control_table(results), "figure": fig}
