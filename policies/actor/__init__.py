"""A trained P3 actor, whichever learner trained it: the learners and presets (``learners``), the
training loop (``train``), the model folder (``model``), planning with it (``plan``, the ``ddpg``
planner) and critic diagnostics (``diagnose``)."""
