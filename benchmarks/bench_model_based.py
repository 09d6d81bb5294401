"""Model-based exploration within a few episodes: the *plan* and *Dyna* variants' control test
after N episodes beside the paper's model-free variants, PID and LQR, and the time each
exploration episode's identification and planning take (docs/model_based.md,
docs/performance.md).

For each model (ideal, realistic), variant and training seed, one A2C run on the simulated rig
of that model, exactly as ``airsled train --variant VARIANT --episodes N`` runs it. After every
exploration episode, and at the end, the paper's control test (§5, Fig. 6: 400 steps from rest
at x = 0.2 m and 1.0 m, the summed reward of the measured position, rig-noise seed 0, as
``airsled control-test``) of what the run deploys at that point: *plan*, the controller planned
on its newest model (its learner before the first); every other variant, its learner's greedy
policy. The table gives the median over the training seeds at the end (as a learned variant's
median is; docs/control.md "Measured") with its 95 % bootstrap CI, how many runs reached 1.2 ×
the ceiling (−5.165 ideal, docs/optimal.md; −5.99 realistic, docs/control.md) and after how
many episodes (the median over the runs that did), and the identification and planning seconds
of every exploration episode (median and largest, warm: after a first short run has compiled
numba's kernels; the budget on a physical rig is the exploration episode, 10 s).
``--baselines``: PID and LQR tuned on each *plan* run's last model (docs/control.md), on the
same control test.

    python benchmarks/bench_model_based.py                          # plan, dyna: 10 seeds, 10 ep.
    python benchmarks/bench_model_based.py --variants base,offpac,er --episodes 101
    python benchmarks/bench_model_based.py --models realistic --configured ideal
    python benchmarks/bench_model_based.py --models realistic --variants base,offpac,er \
        --episodes 101 --selection deterministic --alpha 1e-3    # the rig study's settings

The medians over 30 seeds beside the paper's variants, with learning curves and the track's
ripple, are ``airsled model-based``'s (docs/model_based/STUDY.md); this benchmark keeps the
configured-profile cases below and the timings.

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

# the control test's ceilings and the "reached" rule: the study's (docs/model_based.md)
from airsled.studies.model_based.study import CEILING, WITHIN  # noqa: E402


def seeds_of(text: str) -> list[int]:
    lo, _, hi = text.partition("-")
    return list(range(int(lo), int(hi or lo) + 1))


def two(xs: list[float]) -> str:
    xs = [x for x in xs if x == x]
    return f"{statistics.median(xs):.2f} / {max(xs):.2f}" if xs else "–"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="0-9", help="training seeds, e.g. 0-9")
    ap.add_argument("--episodes", type=int, default=10, help="episodes per run")
    ap.add_argument("--variants", default="plan,dyna")
    ap.add_argument("--models", default="ideal,realistic")
    ap.add_argument("--algo", default="a2c")
    ap.add_argument("--configured", default="true", choices=("true", "off10", "ideal"))
    ap.add_argument("--selection", default="stochastic", choices=("stochastic", "deterministic"))
    ap.add_argument("--alpha", type=float, help="α (default Table 1's 0.01; the rig study: 1e-3)")
    ap.add_argument("--baselines", action="store_true", help="PID, LQR on each plan run's model")
    ap.add_argument("--json", help="also write every run's figures to this JSON file")
    a = ap.parse_args()

    import numpy as np

    from airsled.control import plan_controller
    from airsled.experiments.control import CONTROL_SEED, control_test_policy
    from airsled.metrics import bootstrap_statistic
    from airsled.model_based.plan import DeployedPlan
    from airsled.params import AgentParams, RigProfile, SchemeParams
    from airsled.scheme import Run

    scheme = SchemeParams(n_episodes=a.episodes)
    agent = AgentParams() if a.alpha is None else AgentParams(alpha=a.alpha)
    seeds = seeds_of(a.seeds)
    if any(v in ("plan", "dyna") for v in a.variants.split(",")):  # warm: numba's compile once
        Run(a.algo, "plan", scheme=SchemeParams(n_episodes=3), profile=RigProfile()).run()
    doc: dict = {"episodes": a.episodes, "seeds": seeds, "algo": a.algo, "rows": {},
                 "configured": a.configured}  # fmt: skip
    lines = [
        f"{a.algo}, {a.episodes} episodes, training seeds {a.seeds}; control test on noise seed "
        f"{CONTROL_SEED}; configured profile: {a.configured}; {a.selection} selection, "
        f"α = {agent.alpha:g}",
        "",
        f"| model | variant | median [95 % CI] | min | max | reached {WITHIN} × ceiling "
        "(runs; median episodes) | identify s (median / max) | plan s (median / max) | "
        "identify + plan s | process CPU s |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]

    def row(model: str, name: str, values: list[float], reached: list | None, times=None) -> None:
        v = np.asarray(values)
        med, lo, hi = bootstrap_statistic(v, np.median, batched=lambda b: np.median(b, axis=1))
        got = [r for r in reached or () if r is not None]
        when = f"{len(got)} of {len(v)}; {statistics.median(got):g}" if got else f"0 of {len(v)}"
        if reached is None:  # a controller tuned once: no learning curve
            when = "–"
        identify, plan, total, cpu = times or ([], [], [], [])
        lines.append(
            f"| {model} | {name} | **{med:.3f}** [{lo:.3f}, {hi:.3f}] | {v.min():.3f} | "
            f"{v.max():.3f} | {when} | {two(identify)} | {two(plan)} | "
            f"{two(total)} | {two(cpu)} |"
        )
        doc["rows"][f"{model}/{name}"] = {"median": med, "ci": [lo, hi], "values": values,
                                          "reached": reached}  # fmt: skip

    for model in a.models.split(","):
        profile = RigProfile(model=model)
        target = WITHIN * CEILING[model]
        configured = {
            "true": profile,
            "off10": profile.replace(
                thrust_a_max=1.1 * profile.thrust_a_max, gravity=0.9 * profile.gravity
            ),
            "ideal": RigProfile(),
        }[a.configured]
        for variant in a.variants.split(","):
            combined, reached, identify, plan, total, cpu, runs = [], [], [], [], [], [], []
            baselines: dict[str, list[float]] = {"PID": [], "LQR": []}
            for seed in seeds:
                t0 = time.perf_counter()
                run = Run(a.algo, variant, a.selection, seed, agent, scheme, profile)
                if run.model is not None:
                    run.model.base_profile = configured  # as a rig run configured with it has

                def deployed(run: Run = run, profile: RigProfile = profile) -> float:
                    controller = getattr(run.model, "controller", None)
                    policy = DeployedPlan(controller) if controller is not None else run.learner
                    return float(control_test_policy(policy, profile)["combined"])

                curve = []
                while not run.done:
                    rec = run.run_episode()
                    if rec.kind == "explore" or run.done:
                        curve.append((run.episode, deployed()))
                wall = time.perf_counter() - t0
                final = curve[-1][1]
                combined.append(final)
                reached.append(next((n for n, c in curve if c >= target), None))
                for e in run.model.log if run.model is not None else ():
                    identify.append(e["seconds"].get("identify", float("nan")))
                    if variant == "plan" and "derive" in e["seconds"]:
                        plan.append(e["seconds"]["derive"])
                    total.append(e["seconds"].get("total", float("nan")))
                    cpu.append(e["seconds"].get("process_cpu", float("nan")))
                entry = {"seed": seed, "combined": final, "curve": curve, "wall_s": wall}
                if run.model is not None:
                    entry["log"] = run.model.log
                if a.baselines and variant == "plan" and run.model.profile is not None:
                    for kind, name in (("pid", "PID"), ("lqr", "LQR")):
                        c = DeployedPlan(plan_controller(run.model.profile, kind))
                        baselines[name].append(control_test_policy(c, profile)["combined"])
                        entry[name] = baselines[name][-1]
                runs.append(entry)
                print(f"{model} {variant} seed {seed}: {final:.3f} ({wall:.1f} s)", flush=True)
            row(model, variant, combined, reached, (identify, plan, total, cpu))
            doc["rows"][f"{model}/{variant}"]["runs"] = runs
            for name, values in baselines.items():
                if values:
                    row(model, f"{name} on plan's model", values, None)
    print("\n".join(lines))
    if a.json:
        with open(a.json, "w") as f:
            json.dump(doc, f, indent=1)


if __name__ == "__main__":
    main()
