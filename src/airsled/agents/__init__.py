"""Linear actor-critic agents of the paper: the policy, A2C, A2C(lambda), PPO, and the two
exploration-episode updates (Off-PAC and experience replay). Every update is a compiled kernel
over plain arrays; :class:`AgentState` holds the arrays of one learner."""

from airsled.agents.state import AgentState

__all__ = ["AgentState"]
