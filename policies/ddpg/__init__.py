"""The seed paper's DDPG for P3 (Sec. IV-B, Table II) on stable-baselines3, gradient-norm clipping added.

``config.py``: :class:`DDPGConfig`, every option with its default; ``TABLE_II`` (the ``table-ii``
preset) is ``DDPGConfig()``.  ``agent.py``: :class:`~uav_twin.policies.ddpg.agent.ClippedDDPG`.
"""

from uav_twin.policies.ddpg.config import TABLE_II, DDPGConfig

__all__ = ["TABLE_II", "DDPGConfig"]
