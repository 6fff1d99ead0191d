"""kneesim: the umbrella of the project: command line, walking sessions, and (later) the ROS graph."""
