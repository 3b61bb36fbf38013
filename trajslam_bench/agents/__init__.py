"""Agents: one interface for both levels, the classic baselines, a registry that loads by name.

>>> from trajslam_bench.agents import make_agent, agent_names
>>> agent_names("high")
['random', 'nearest-landmark', 'frontier']
>>> planner = make_agent("low", "greedy-uncertainty")
"""

from trajslam_bench.agents.base import (
    Agent, DecisionContext, SensingConfig, Truth, agent_names, make_agent, register_agent,
)

__all__ = ["Agent", "DecisionContext", "SensingConfig", "Truth", "agent_names", "make_agent", "register_agent"]
