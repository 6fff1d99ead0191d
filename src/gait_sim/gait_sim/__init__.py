"""gait_sim: a planar pybullet model of a person walking with a powered knee prosthesis.

No ROS import here: the ROS node that wraps the plant lives in ``gait_sim.node``.
"""
