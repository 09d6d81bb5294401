"""Model-based exploration within a few episodes: the *plan* and *Dyna* variants' control test
after N episodes, and the time each exploration episode's identification and planning take
(docs/model_based.md, docs/performance.md).

For each model (ideal, realistic) and training seed, one A2C run of N episodes (default 10:
five training episodes, five exploration episodes) with the variant, on the simulated rig of
that model, exactly as ``airsled train --variant plan --episodes 10`` runs it (the Python-driven
loop). Then the paper's control test (§5, Fig. 6: 400 steps from rest at x = 0.2 m and 1.0 m,
the summed reward of the measured position, rig-noise seed 0, as ``airsled control-test``) of
what the run deploys: *plan*, the controller planned on its last model; *Dyna*, its learner's
greedy policy. The table gives the median over the training seeds (as a learned variant's
median is; docs/control.md "Measured") with its 95 % bootstrap CI, and the identification and
planning seconds of every exploration episode (median and largest; the budget on a physical rig
is the exploration episode, 10 s).

    python benchmarks/bench_model_based.py                          # 10 seeds, 10 episodes
    python benchmarks/bench_model_based.py --seeds 0-29 --variants plan --json /tmp/mb.json
    python benchmarks/bench_model_based.py --models realistic --configured ideal

``--configured``: the profile the run is configured with, which the fit starts from and takes
every value it does not fit from (on a physical rig: the default or ``airsled calibrate``'s).
``true`` (default): the simulated rig's own. ``off10``: thrust a_max +10 %, gravity -10 %
(a parametric error the fit must correct). ``ideal``: the ideal model on whatever rig, a
structurally wrong model on the realistic one (no latency, no sensor chain, no wires).
"""

from __future__ import annotations

import argparse
import json
import statistics
import time


def seeds_of(text: str) -> list[int]:
    lo, _, hi = text.partition("-")
    return list(range(int(lo), int(hi or lo) + 1))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="0-9", help="training seeds, e.g. 0-9")
    ap.add_argument("--episodes", type=int, default=10, help="episodes per run")
    ap.add_argument("--variants", default="plan,dyna")
    ap.add_argument("--models", default="ideal,realistic")
    ap.add_argument("--algo", default="a2c")
    ap.add_argument("--configured", default="true", choices=("true", "off10", "ideal"))
    ap.add_argument("--json", help="also write every run's figures to this JSON file")
    a = ap.parse_args()

    import numpy as np

    from airsled.experiments.control import CONTROL_SEED, control_test_policy
    from airsled.metrics import bootstrap_statistic
    from airsled.params import RigProfile, SchemeParams
    from airsled.scheme import Run

    scheme = SchemeParams(n_episodes=a.episodes)
    seeds = seeds_of(a.seeds)
    doc: dict = {"episodes": a.episodes, "seeds": seeds, "algo": a.algo, "rows": {},
                 "configured": a.configured}  # fmt: skip
    lines = [
        f"{a.algo}, {a.episodes} episodes, training seeds {a.seeds}; control test on noise seed "
        f"{CONTROL_SEED}; configured profile: {a.configured}",
        "",
        "| model | variant | median [95 % CI] | min | max | identify s (median / max) | "
        "plan s (median / max) | identify + plan s (max) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for model in a.models.split(","):
        profile = RigProfile(model=model)
        configured = {
            "true": profile,
            "off10": profile.replace(
                thrust_a_max=1.1 * profile.thrust_a_max, gravity=0.9 * profile.gravity
            ),
            "ideal": RigProfile(),
        }[a.configured]
        for variant in a.variants.split(","):
            combined, identify, plan, total, runs = [], [], [], [], []
            for seed in seeds:
                t0 = time.perf_counter()
                run = Run(a.algo, variant, "stochastic", seed, scheme=scheme, profile=profile)
                run.model.base_profile = configured  # as a rig run configured with it has
                run.run()
                wall = time.perf_counter() - t0
                deployed = run.model.controller if variant == "plan" else None
                policy = deployed if deployed is not None else run.learner
                res = control_test_policy(policy, profile)
                combined.append(res["combined"])
                for e in run.model.log:
                    identify.append(e["seconds"].get("identify", float("nan")))
                    if "derive" in e["seconds"]:
                        plan.append(e["seconds"]["derive"])
                    total.append(e["seconds"].get("total", float("nan")))
                runs.append(
                    {
                        "seed": seed,
                        "combined": res["combined"],
                        "x0=0.2": res["x0=0.2"]["reward"],
                        "x0=1.0": res["x0=1.0"]["reward"],
                        "identified": [e["identified"] for e in run.model.log],
                        "log": run.model.log,
                        "wall_s": wall,
                    }
                )
                print(f"{model} {variant} seed {seed}: {res['combined']:.3f} ({wall:.1f} s)",
                      flush=True)  # fmt: skip
            values = np.asarray(combined)
            med, lo, hi = bootstrap_statistic(
                values, np.median, batched=lambda b: np.median(b, axis=1)
            )

            def two(xs: list[float]) -> str:
                xs = [x for x in xs if x == x]
                return f"{statistics.median(xs):.2f} / {max(xs):.2f}" if xs else "–"

            lines.append(
                f"| {model} | {variant} | **{med:.3f}** [{lo:.3f}, {hi:.3f}] | "
                f"{values.min():.3f} | {values.max():.3f} | {two(identify)} | {two(plan)} | "
                f"{max(total):.2f} |"
            )
            doc["rows"][f"{model}/{variant}"] = {
                "median": med, "ci": [lo, hi], "runs": runs,
            }  # fmt: skip
    print("\n".join(lines))
    if a.json:
        with open(a.json, "w") as f:
            json.dump(doc, f, indent=1)


if __name__ == "__main__":
    main()
