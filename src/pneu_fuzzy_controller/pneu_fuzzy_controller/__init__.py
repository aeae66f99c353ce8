"""Sugeno fuzzy PD position controller (ROS-free core) and its node."""
