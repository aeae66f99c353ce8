"""The rig's node graph: the launch file that starts the plant, the controller and the experiment,
the one definition of the graph and its defaults.
"""
