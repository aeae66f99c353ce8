"""ROS-free analysis of the rig's experiments: designs, response metrics, the trials table,
RSM/ANOVA, the comparison with the paper, the desirability optimum and its confirmation, the
report, and the analyze command.
"""
