"""What exploration episodes do (paper §3.1-3.2): the exploration policy that re-seeds the start
state (:mod:`.halves`) and the exploration-episode updates, the paper's variants: none
(:mod:`.none`, the base algorithms), Off-PAC (:mod:`.offpac`) and experience replay
(:mod:`.replay`). Each is one file and one line of :mod:`airsled.learners.registry`."""
