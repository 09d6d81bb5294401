"""``airsled tune``: hyperparameter search on Optuna (docs/tuning.md).

``space``     the search space (TOML), checked against every parameter's domain
``objective`` one trial: a configuration trained on the search seeds, scored, with pruning
``storage``   Optuna storages (a journal file, or PostgreSQL with heartbeats), made safe to
              share (tables created under a lock), to lose (a full disk, a torn record) and to
              show (no password)
``study``     the study, its sampler seeds and its worker threads
``workers``   worker processes
``report``    best.toml, TUNING.md and the held-out evaluation
``run``       what the command does: flags checked, the study opened and run, the report;
              ``--out`` under the output rule of every command (airsled.experiments.outdir)
``cli``       the command's options

Nothing here imports Optuna at module level.
"""
