"""``airsled tune``: hyperparameter search on Optuna (issue #10).

``space``     the search space (TOML), checked against every parameter's domain
``objective`` one trial: a configuration trained on the search seeds, scored, with pruning
``study``     Optuna storages (a journal file, or PostgreSQL with heartbeats), workers
``report``    best.toml, TUNING.md and the held-out evaluation
``cli``       the command

Nothing here imports Optuna at module level.
"""
