"""The offline uses of the plant model: the batch closed loop (the node graph's numerical twin) and
calibration of the plant to recordings.
"""
