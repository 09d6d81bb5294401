"""The project's studies, one package each: ``reproduce`` (the paper's figures and claims),
``readings`` (which readings of the paper its results depend on), ``rigfit`` (the realistic
model's assumed values against the paper's Table 2) and ``generalize`` (the pseudo-episodic
scheme on other Gymnasium tasks and learners).

A study package holds its ``command`` (the command-line options; it imports only typer at
module level, and calls the study and then the report), its ``study`` (what runs) and its
``report`` (what is written); the study never imports its report. The modules here, beside the
packages, are what several studies share: :mod:`~airsled.studies.plan` (the paper's four
studies of one reproduction), :mod:`~airsled.studies.registry` (the readings of the paper),
:mod:`~airsled.studies.options` (the study flags) and :mod:`~airsled.studies.tables`. What every
study and command shares (runs, run directories, claims, control tests, figures) is the bench,
:mod:`airsled.experiments`.
"""
