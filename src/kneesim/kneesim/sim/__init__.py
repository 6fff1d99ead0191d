"""The in-process fast path: the one closed loop of plant and controller, and the walking and
tuning sessions built on it."""
