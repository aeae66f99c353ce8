"""What every node of the rig shares: start-up, ``--help`` and parameter checking (``params``),
signals and the Jazzy run pattern (``program``), exit statuses (``status``), the executor-free
1 kHz loop (``loop``), real-time scheduling (``scheduling``) and package files (``resources``).

Importing this package imports nothing from ROS; ``resources`` and ``status`` stay ROS-free.
"""
