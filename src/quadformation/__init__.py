"""quadformation: multi-agent quadrotor formation flight for reinforcement learning."""

from .scenario import Scenario, list_scenarios, load_scenario

__all__ = ["Scenario", "list_scenarios", "load_scenario"]
__version__ = "0.1.0"
