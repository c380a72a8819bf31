"""Scenarios and the offline closed-loop engine, without ROS."""
