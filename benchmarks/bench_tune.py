"""Speed of ``airsled tune``. Figures go to docs/performance.md and docs/tuning.md.

    python benchmarks/bench_tune.py                       # embedded storage only
    python benchmarks/bench_tune.py --pg postgresql://... # and PostgreSQL
    python benchmarks/bench_tune.py --quick               # 40 trials instead of 200
    python benchmarks/bench_tune.py --algo ppo --variant er   # a costlier trial

What it measures, each trial being A2C, 10 seeds x 101 episodes on the ideal model with the
default search space (as ``airsled tune --seeds 0-9``; ``--algo``/``--variant`` choose another
of the nine):

1. one trial against the same ``airsled train`` grid (one thread each; best of 3);
2. the study's own overhead: N trials through Optuna (TPE sampler, storage, reports to the
   pruner), 2 threads, against the very same N configurations run in a 2-thread pool without
   Optuna: overhead = 1 - direct / study wall time. Embedded journal file (N trials), then
   PostgreSQL (N/2 trials), in 2 threads and in 2 worker processes (``--parallel processes``,
   the default with ``--storage``; their start-ups included);
3. N trials' wall time on 2 threads (target: 200 trials <= 5 minutes on 2 cores);
4. threads or processes (N/5 trials) on a journal file: 2 threads, or 2 worker processes;
5. pruning (N/2 trials): the same study (same sampler seed) with the median pruner and
   without, wall time and best in-search value;
6. the fixed cost of a trial (``--only fixed``; 60 trials a storage and pruner, 1 thread): trials
   that train nothing but draw their parameters and report 5 random values as a real trial does,
   with no pruner, airsled's median pruner (one read of the study a trial) and Optuna's own
   ``MedianPruner`` (a read at each report); on PostgreSQL also the SQL statements a trial.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import platform
import tempfile
import time
import uuid
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from airsled.config import RunConfig
from airsled.experiments.runner import execute
from airsled.tune import objective as obj
from airsled.tune import study as st
from airsled.tune import workers
from airsled.tune.space import apply, default_space

CONFIG = RunConfig(algos=("a2c",), variants=("base",), seeds=tuple(range(10)))


def trial_vs_train(repeats: int = 3) -> dict[str, float]:
    settings = obj.Settings()
    obj.evaluate(CONFIG, settings)  # warm (compiles)
    best_train = best_trial = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        execute(CONFIG, None, jobs=1)
        best_train = min(best_train, time.perf_counter() - t)
        t = time.perf_counter()
        obj.evaluate(CONFIG, settings, lambda s, v: False)
        best_trial = min(best_trial, time.perf_counter() - t)
    return {"train_s": best_train, "trial_s": best_trial, "ratio": best_trial / best_train}


def study_run(
    storage: object,
    label: str,
    n: int,
    pruner: str,
    jobs: int = 2,
    processes: tuple[str | None, Path | None] | None = None,
) -> dict:
    """N trials of a new study, in ``jobs`` threads, or in ``jobs`` worker processes when
    ``processes`` = (the storage URL, or None and the journal's folder) is given."""
    space = default_space(CONFIG)
    name = f"bench-{uuid.uuid4().hex[:8]}"
    ts = st.open_study(
        name, storage, CONFIG, space, obj.Settings(), pruner=pruner, sampler_seed=0,
        storage_label=label,
    )  # fmt: skip
    t = time.perf_counter()
    if processes is None:
        st.optimize(ts, n_trials=n, timeout=None, jobs=jobs)
    else:
        url, folder = processes
        source = workers.StudySource(
            name, url, folder, st.HEARTBEAT_S, st.GRACE_S, CONFIG, space, obj.Settings(),
            pruner, 0, label,
        )  # fmt: skip
        workers.optimize_processes(source, n_trials=n, timeout=None, jobs=jobs)
    wall = time.perf_counter() - t
    trials = ts.study.get_trials(deepcopy=False)
    complete = [x for x in trials if x.state.name == "COMPLETE"]
    return {
        "wall_s": wall,
        "trials": len(trials),
        "complete": len(complete),
        "pruned": sum(1 for x in trials if x.state.name == "PRUNED"),
        "best": max(x.value for x in complete),
        "params": [x.params for x in trials if x.state.name == "COMPLETE"],
        "study": ts,
    }


def direct(params: list[dict], jobs: int = 2) -> float:
    """The same configurations, trained and scored without Optuna."""
    configs = [apply(CONFIG, p) for p in params]
    settings = obj.Settings()
    t = time.perf_counter()
    with ThreadPoolExecutor(max_workers=jobs) as pool:
        list(pool.map(lambda c: obj.evaluate(c, settings), configs))
    return time.perf_counter() - t


def overhead(storage: object, label: str, n: int, processes: tuple | None = None) -> dict:
    run = study_run(storage, label, n, pruner="none", processes=processes)
    d = direct(run["params"])
    return {
        "storage": label,
        "parallel": "threads" if processes is None else "processes",
        "trials": n,
        "study_s": run["wall_s"],
        "direct_s": d,
        "overhead": 1.0 - d / run["wall_s"],
    }


def threads_vs_processes(n: int) -> dict:
    """The same study on one journal file: 2 threads, or 2 worker processes (their start-ups
    included)."""
    out = {"trials": n}
    with tempfile.TemporaryDirectory() as tmp:
        for how in ("threads", "processes"):
            folder = Path(tmp) / how
            folder.mkdir()
            storage = st.open_storage(None, folder)
            where = None if how == "threads" else (None, folder)
            out[f"{how}_s"] = study_run(storage, "journal", n, "none", processes=where)["wall_s"]
    return out


def pruning(n: int) -> dict:
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        for pruner in ("none", "median"):
            (Path(tmp) / pruner).mkdir()
            storage = st.open_storage(None, Path(tmp) / pruner)
            r = study_run(storage, pruner, n, pruner=pruner)
            out[pruner] = {k: r[k] for k in ("wall_s", "complete", "pruned", "best")}
    out["saved"] = 1.0 - out["median"]["wall_s"] / out["none"]["wall_s"]
    return out


def fixed_cost(open_storage, label: str, n: int = 60) -> dict:
    """ms and SQL statements a trial of a trial that trains nothing (see the module's 6.)."""
    import numpy as np
    import optuna
    from sqlalchemy import event

    out = {}
    real_evaluate = st.evaluate

    def no_training(config, settings, report=None, stop=None, on_episode=None):
        value = float(rng.normal(-10.0, 3.0))
        for k in (4, 9, 14, 19, 24):  # where a 101-episode trial reports
            if report is not None and report(k, value + k):
                raise obj.Pruned(k)
        return obj.TrialResult(value, {"x": value}, {"x": [value] * 10}, 0)

    for pruner in ("none", "median", "optuna-median"):
        rng = np.random.default_rng(0)
        storage = open_storage()
        ts = st.open_study(
            f"fixed-{uuid.uuid4().hex[:8]}",
            storage,
            CONFIG,
            default_space(CONFIG),
            obj.Settings(),
            pruner="none" if pruner == "none" else "median",
            sampler_seed=0,
            storage_label=label,
        )
        if pruner == "optuna-median":
            ts.study.pruner = optuna.pruners.MedianPruner(n_startup_trials=5, n_warmup_steps=5)
        statements = itertools.count()
        engine = getattr(getattr(storage, "_backend", storage), "engine", None)
        if engine is not None:
            event.listen(engine, "before_cursor_execute", lambda *_, c=statements: next(c))
        st.evaluate = no_training
        try:
            t = time.perf_counter()
            st.optimize(ts, n_trials=n, timeout=None, jobs=1)
            wall = time.perf_counter() - t
        finally:
            st.evaluate = real_evaluate
        out[pruner] = {"ms_per_trial": 1000 * wall / n}
        if engine is not None:
            out[pruner]["statements_per_trial"] = next(statements) / n
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--pg", help="PostgreSQL URL for the shared-storage overhead")
    ap.add_argument("--trials", type=int, default=None)
    ap.add_argument("--algo", default="a2c", help="the trial's algorithm (default: a2c)")
    ap.add_argument("--variant", default="base", help="the trial's variant (default: base)")
    ap.add_argument("--json", help="also write the figures to this JSON file")
    parts = ("trial", "embedded", "postgresql", "processes", "pruning", "fixed")
    ap.add_argument(
        "--only",
        nargs="+",
        choices=parts,
        default=[p for p in parts if p != "fixed"],
        help="parts to run",
    )
    a = ap.parse_args()
    n = a.trials or (40 if a.quick else 200)
    global CONFIG
    CONFIG = RunConfig(algos=(a.algo,), variants=(a.variant,), seeds=tuple(range(10)))
    load0 = os.getloadavg()[0]
    res: dict = {
        "machine": f"{platform.machine()}, {os.cpu_count()} CPUs, load {load0:.1f}",
        "trial": f"{a.algo}/{a.variant}, 10 seeds x 101 episodes",
    }
    if "trial" in a.only:
        res["trial_vs_train"] = trial_vs_train()
        print("trial vs train:", res["trial_vs_train"], flush=True)
    if "embedded" in a.only:
        with tempfile.TemporaryDirectory() as tmp:
            res["embedded"] = overhead(st.open_storage(None, Path(tmp)), "journal", n)
        print("embedded:", res["embedded"], flush=True)
    if a.pg and "postgresql" in a.only:
        m = max(20, n // 2)
        res["postgresql"] = overhead(st.open_storage(a.pg, None), "postgresql", m)
        print("postgresql, threads:", res["postgresql"], flush=True)
        storage = st.open_storage(a.pg, None)
        res["postgresql_processes"] = overhead(storage, "postgresql", m, processes=(a.pg, None))
        print("postgresql, processes:", res["postgresql_processes"], flush=True)
    if "processes" in a.only:
        res["threads_vs_processes"] = threads_vs_processes(max(20, n // 5))
        print("threads vs processes:", res["threads_vs_processes"], flush=True)
    if "pruning" in a.only:
        res["pruning"] = pruning(n // 2)
        print("pruning:", res["pruning"], flush=True)
    if "fixed" in a.only:
        with tempfile.TemporaryDirectory() as tmp:
            folders = iter(range(10))

            def journal() -> object:
                d = Path(tmp) / str(next(folders))
                d.mkdir()
                return st.open_storage(None, d)

            res["fixed"] = {"journal": fixed_cost(journal, "journal")}
            if a.pg:
                res["fixed"]["postgresql"] = fixed_cost(lambda: st.open_storage(a.pg, None), "pg")
        print("fixed cost of a trial:", res["fixed"], flush=True)
    res["load_after"] = os.getloadavg()[0]
    print(f"load average {load0:.1f} before, {res['load_after']:.1f} after")
    if a.json:
        Path(a.json).write_text(json.dumps(res, indent=1, default=str))


if __name__ == "__main__":
    main()
