"""ROS tools: the launch supervisor and graph definition, the composed loop pair, the MCAP
recorder, and the bag and topic commands."""
