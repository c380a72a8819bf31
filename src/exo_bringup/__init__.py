"""Orchestration of a ROS 2 graph run: node processes, the domain lease, the bag recorder."""
