"""What every kneesim package shares: the graph's contract, the sample types, the validated
YAML loading and the ROS node support. No algorithm lives here, and only ``node_support``
imports rclpy."""
