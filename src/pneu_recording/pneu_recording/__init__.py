"""A ROS-free, rosbag2-compatible MCAP writer and reader for the rig's recordings (serialized CDR
in, arrays out).
"""
