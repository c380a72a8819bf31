"""The project's ROS 2 parameter files (exo_defaults.yaml, scenarios/), shipped as package data."""
