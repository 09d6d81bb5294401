"""The controllers a model gives, on the paper's control test: the table of docs/control.md.

For each case a controller is planned (DP) or tuned (PID, LQR) on a *model* and run on a
*plant*, the control test (paper §5, Fig. 6: 400 steps from rest at x = 0.2 m and 1.0 m, the
summed reward of the measured position) over noise seeds 0..N-1; the table gives the median
combined reward with its 95 % bootstrap CI (airsled.metrics) and the medians of each start.

    a  ideal model      -> ideal plant
    b  realistic model  -> realistic plant (the DP row is the realistic model's ceiling)
    c  ideal model      -> realistic plant (structurally wrong: no latency, no sensor chain)
    d1 realistic model without wires -> realistic plant with strong wires toward the centre
    d2 realistic model without wires -> realistic plant with strong wires toward the ends
       (d1*, d2*: the same plants with their true model, what the wires alone cost)
    e1 realistic model, thrust +3 % and gravity -3 % -> realistic plant (a fit's error:
       the target of ``airsled identify`` is 3 %)
    e2 realistic model, thrust -3 % and gravity +3 % -> realistic plant

It also times the planning a *plan* learner would do inside one exploration episode (10 s on
the host): fitting the estimator and solving the DP, warm (after numba's first compile).

    python benchmarks/bench_control.py                  # 30 seeds
    python benchmarks/bench_control.py --seeds 8 --json /tmp/control.json
    python benchmarks/bench_control.py --floor-sweep    # the estimator's ACCEL_STD_FLOOR
"""

from __future__ import annotations

import argparse
import json
import pickle
import statistics
import time

# The unmodelled wires of cases d1 and d2 (assumed, beyond the paper: a stronger, wider version
# of paper §4.1's hanging wires, so that both starts, 0.2 m and 1.0 m, lie inside their zones)
STRONG_WIRE_ZONE = 0.5  # m
STRONG_WIRE_ACCEL = 0.3  # m/s^2 at the very end; negative pulls toward the end
FIT_ERROR = 0.03  # relative error of thrust and gravity in cases e1, e2


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=30, help="noise seeds 0..N-1 per case")
    ap.add_argument("--timing-repeats", type=int, default=3)
    ap.add_argument("--json", help="also write the figures to this JSON file")
    ap.add_argument(
        "--floor-sweep",
        action="store_true",
        help="instead: the DP's median on cases b, e1, e2 against the estimator's floor",
    )
    a = ap.parse_args()

    from airsled.control.controller import control_test
    from airsled.control.planner import plan_controller, plan_dp
    from airsled.params import RigProfile

    ideal = RigProfile()
    real = RigProfile(model="realistic")
    no_wires = real.replace(wire_accel=0.0, wire_accel_std=0.0)
    strong = {"wire_zone": STRONG_WIRE_ZONE, "wire_accel": STRONG_WIRE_ACCEL}
    toward_centre = real.replace(**strong)
    toward_ends = real.replace(**{**strong, "wire_accel": -STRONG_WIRE_ACCEL})
    e = FIT_ERROR
    cases = {
        "a": ("ideal", ideal, ideal),
        "b": ("realistic", real, real),
        "c": ("ideal", ideal, real),
        "d1": ("realistic, no wires", no_wires, toward_centre),
        "d1*": ("true (strong wires)", toward_centre, toward_centre),
        "d2": ("realistic, no wires", no_wires, toward_ends),
        "d2*": ("true (wires to ends)", toward_ends, toward_ends),
        "e1": (
            "thrust +3 %, G -3 %",
            real.replace(thrust_a_max=real.thrust_a_max * (1 + e), gravity=real.gravity * (1 - e)),
            real,
        ),
        "e2": (
            "thrust -3 %, G +3 %",
            real.replace(thrust_a_max=real.thrust_a_max * (1 - e), gravity=real.gravity * (1 + e)),
            real,
        ),
    }
    if a.floor_sweep:
        floor_sweep(cases, a.seeds)
        return
    plans: dict[tuple[str, str], object] = {}
    seeds = range(a.seeds)
    out: dict[str, dict] = {"seeds": a.seeds, "cases": {}, "plans": {}}
    print(f"control test, {a.seeds} noise seeds; median combined [95 % CI] (median 0.2 / 1.0)")
    for case, (model_name, model, plant) in cases.items():
        for kind in ("dp", "pid", "lqr"):
            key = (repr(model), kind)
            if key not in plans:
                plans[key] = plan_controller(model, kind)
                info = {k: v for k, v in plans[key].info.items() if k != "gain"}
                out["plans"][f"{model_name}/{kind}"] = info
            res = control_test(plans[key], plant, seeds)
            s = res.summary()
            out["cases"][f"{case}/{kind}"] = {**s, "model": model_name, "plant": repr(plant)}
            print(
                f"{case:>3} {kind:<3} {model_name:<20} {s['median']:8.3f} "
                f"[{s['ci'][0]:.3f}, {s['ci'][1]:.3f}]  "
                f"({s['median_x0=0.2']:.3f} / {s['median_x0=1.0']:.3f})",
                flush=True,
            )
    for name, info in out["plans"].items():
        print(f"plan {name}: {json.dumps(info)}")
    names = {repr(model): name for name, model, _ in cases.values()}
    for (model_repr, kind), c in plans.items():
        if kind == "lqr":
            print(f"lqr gain, {names[model_repr]}: {[round(k, 4) for k in c.info['gain']]}")
    out["estimator"] = estimator_report(plans[(repr(real), "dp")], real, a.seeds)

    # planning time of the latency-aware DP on the realistic model, warm
    times: dict[str, list[float]] = {
        "estimator_seconds": [],
        "solve_seconds": [],
        "plan_seconds": [],
        "cpu_seconds": [],
    }
    for _ in range(a.timing_repeats):
        c = plan_dp(real)
        for k in times:
            times[k].append(c.info[k])
    med = {k: statistics.median(v) for k, v in times.items()}
    start = time.perf_counter()
    blob = pickle.dumps(c)
    pickle.loads(blob)
    med["pickle_seconds"] = time.perf_counter() - start
    out["timing"] = {**med, "repeats": a.timing_repeats, "pickle_bytes": len(blob)}
    print(
        f"plan_dp(realistic), warm, median of {a.timing_repeats}: estimator fit "
        f"{med['estimator_seconds']:.2f} s + DP solve {med['solve_seconds']:.2f} s = "
        f"{med['plan_seconds']:.2f} s wall, {med['cpu_seconds']:.2f} s CPU (an exploration "
        f"episode is 10 s); pickled {len(blob) / 1e6:.2f} MB"
    )
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(out, fh, indent=1)


def estimator_report(dp, real, n_seeds: int) -> dict:
    """The fitted measurement model, and what the estimator costs the DP: the same plan fed the
    rig's true state (a perfect sensor, reward still on the measured x) against its estimate."""
    import math

    import numpy as np

    from airsled.control.estimator import measurement_model
    from airsled.rig import kernels
    from airsled.rig.simulated import SimulatedRig

    m = dp.measurement
    d = real.target + real.sensor_offset
    std = math.sqrt(m.sensor_var * d**4 + m.position_var)
    oracle = dp.fresh()
    oracle.measurement = measurement_model(real.replace(model="ideal"))
    combined = {"estimate": [], "true state": []}
    for seed in range(n_seeds):
        for name, base in (("estimate", dp), ("true state", oracle)):
            total = 0.0
            for x0 in (0.2, 1.0):
                rig = SimulatedRig(real, np.random.default_rng(seed), start_x=x0)
                c = base.fresh()
                obs = rig.observe()
                c.reset(obs)
                for _ in range(400):
                    a = c.act(obs if name == "estimate" else rig.true_state())
                    obs = rig.step(a)
                    total += kernels.reward(rig.kernel_params, obs[0])
            combined[name].append(total)
    med = {k: float(np.median(v)) for k, v in combined.items()}
    print(
        f"estimator: lag {m.lag * 1e3:.1f} ms, noise std at the target {std * 1e3:.2f} mm; "
        f"DP median on the realistic model fed its estimate {med['estimate']:.3f}, fed the "
        f"true state {med['true state']:.3f} ({n_seeds} seeds)"
    )
    return {"lag_s": m.lag, "noise_std_at_target_m": std, "median": med}


def floor_sweep(cases: dict, n_seeds: int) -> None:
    """The latency-aware DP's median on cases b, e1 and e2 for several estimator floors."""
    import numpy as np

    from airsled.control.controller import control_test
    from airsled.control.planner import plan_dp

    print(f"ACCEL_STD_FLOOR (m/s^2) | median b | e1 | e2  ({n_seeds} seeds)")
    for floor in (0.005, 0.02, 0.05, 0.1, 0.2):
        row = []
        for case in ("b", "e1", "e2"):
            _, model, plant = cases[case]
            c = plan_dp(model, accel_std_floor=floor)
            row.append(float(np.median(control_test(c, plant, range(n_seeds)).combined)))
        print(f"{floor:<6} | " + " | ".join(f"{r:.3f}" for r in row), flush=True)


if __name__ == "__main__":
    main()
