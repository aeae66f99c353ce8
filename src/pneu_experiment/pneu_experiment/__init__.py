"""Experiment sequencing, metrics, statistics (ROS-free cores) and the experiment node."""
