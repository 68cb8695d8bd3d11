"""Policies: P2 placement, P3 environment, DDPG training, exact and heuristic planners."""
