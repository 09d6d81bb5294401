"""The Python side of the model-based exploration-episode updates, *plan* and *Dyna*
(docs/model_based.md): the run's transitions, the rig model identified from them during every
exploration episode (:mod:`.episodes`), the controller planned on it (:mod:`.plan`) or the
simulated training steps on it (:mod:`.dyna`). The registry
(:mod:`airsled.learners.registry`) names them; the scheme calls them at the episodes'
boundaries. Beside the learning core: they use :mod:`airsled.identify` and
:mod:`airsled.control`, which the core never imports.
"""
