"""The project's studies, one package each: ``<name>/{command,study,report}.py``.

``command.py`` holds the command-line face (it imports only typer at module level),
``study.py`` runs the grid and writes its results, ``report.py`` renders them; the command calls
the report, and the study never imports it.
"""
