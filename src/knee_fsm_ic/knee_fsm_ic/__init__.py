"""knee_fsm_ic: finite-state-machine impedance control of a powered knee.

Plain Python (no ROS import): phases, the impedance law, Dempster-Shafer and
threshold gait-event detection, and per-gait-cycle features. The ROS node that
wraps it lives in ``knee_fsm_ic.node``.
"""
