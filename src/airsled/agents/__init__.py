"""Linear actor-critic update rules of the paper, each a compiled kernel over plain arrays: the
policy (softmax, selection, the eq. 12 ratio), A2C, A2C(lambda), PPO, and the two
exploration-episode updates (Off-PAC and experience replay). The learners that compose them
with the Fourier basis live in :mod:`airsled.learners`."""
