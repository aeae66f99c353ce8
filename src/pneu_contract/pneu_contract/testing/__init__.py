"""Stand-ins for hardware, shipped with the contract as ros2_control ships its mock components:
``driver_double`` is a valve driver written against the contract alone (no ``pneu_plant``)."""
