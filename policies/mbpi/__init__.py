"""Model-based policy iteration with a DDPG actor (docs/mbpi.md): the ``model-pi`` preset.

``config.py``: :class:`MBPIConfig`, every option with its default; ``MODEL_PI`` is ``MBPIConfig()``.
``agent.py``: :class:`~uav_twin.policies.mbpi.agent.ModelBasedPI`, a subclass of the paper's DDPG.
"""

from uav_twin.policies.mbpi.config import MODEL_PI, MBPIConfig

__all__ = ["MODEL_PI", "MBPIConfig"]
