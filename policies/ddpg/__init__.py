"""DDPG for P3 with the seed paper's Table II (stable-baselines3, gradient-norm clipping added)."""
