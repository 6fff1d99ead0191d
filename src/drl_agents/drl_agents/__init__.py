"""drl_agents."""
