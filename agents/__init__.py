"""Controller agents: the neural-abstraction agent and RL baselines."""
