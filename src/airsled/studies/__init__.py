"""The paper's studies, one package each: ``reproduce`` (the paper's figures and claims),
``readings`` (which readings of the paper its results depend on) and ``rigfit`` (the realistic
model's assumed values against the paper's Table 2).

A study package holds its ``command`` (the command-line options; it calls the study and then
the report), its ``study`` (what runs) and its ``report`` (what is written). The modules here,
beside the packages, are what several studies share: :mod:`~airsled.studies.plan` (the paper's
four studies of one reproduction) and :mod:`~airsled.studies.registry` (the readings of the
paper). What every study and command shares (runs, run directories, claims, control tests,
figures) is the bench, :mod:`airsled.experiments`.
"""
