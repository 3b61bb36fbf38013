"""Agents: the classic baselines of both levels, and the names users subclass and register with.

>>> from trajslam_bench.agents import make_agent, agent_names
>>> agent_names("high")
['random', 'nearest-landmark', 'frontier']
>>> planner = make_agent("low", "greedy-uncertainty")

Write your own by subclassing :class:`Agent` (see :mod:`trajslam_bench.contract`) and
registering it (:func:`register_agent`, see :mod:`trajslam_bench.registry`).
"""

from trajslam_bench.contract import Agent, DecisionContext, SensingConfig, Truth
from trajslam_bench.registry import AgentSpec, agent_names, agent_spec, agent_specs, make_agent, register_agent

__all__ = ["Agent", "DecisionContext", "SensingConfig", "Truth", "AgentSpec", "agent_names", "agent_spec",
           "agent_specs", "make_agent", "register_agent"]
