"""The HiMemVLN agent: wires perception -> memory -> navigator for one episode.

Imports no environment: the runner and the robot server are where agents meet environments.
"""

from himemvln.agent.agent import AgentConfig, HiMemVLNAgent
from himemvln.agent.records import AgentStep, EpisodeLog

__all__ = ["AgentConfig", "AgentStep", "EpisodeLog", "HiMemVLNAgent"]
