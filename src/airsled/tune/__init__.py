"""``airsled tune``: hyperparameter search on Optuna (docs/tuning.md).

``space``     the search space (TOML), checked against every parameter's domain
``objective`` one trial: a configuration trained on the search seeds, scored, with pruning
``storage``   Optuna storages (a journal file, or PostgreSQL with heartbeats), made safe to
              share (tables created under a lock), to lose (a full disk, a torn record) and to
              show (no password)
``study``     the study, its sampler seeds and its worker threads
``workers``   worker processes
``outdir``    the tune directory, replaced by --overwrite only with a complete study
``report``    best.toml, TUNING.md and the held-out evaluation
``cli``       the command

Nothing here imports Optuna at module level.
"""
