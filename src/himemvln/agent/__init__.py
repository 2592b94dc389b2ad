"""The HiMemVLN agent: wires perception -> memory -> navigator for one episode.

Imports no environment: the runner and the robot server are where agents meet environments.
"""

from himemvln.agent.agent import AgentConfig, HiMemVLNAgent

__all__ = ["AgentConfig", "HiMemVLNAgent"]
