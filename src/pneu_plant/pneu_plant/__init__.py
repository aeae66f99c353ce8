"""Servo-pneumatic rig physics (ROS-free core) and the plant node."""
