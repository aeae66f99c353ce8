"""Shared set-up for the cross-package and node-graph tests.

Node processes get a ROS domain of their own per test session and Fast DDS over UDP only: a
killed process leaves shared-memory locks behind (``RTPS_TRANSPORT_SHM Error``) that would
disturb the next test.
"""

import os
import random
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / 'tools'))
sys.path.insert(0, str(Path(__file__).resolve().parent))

os.environ.setdefault('ROS_DOMAIN_ID', str(random.Random(os.getpid()).randint(100, 199)))
os.environ['FASTDDS_BUILTIN_TRANSPORTS'] = 'UDPv4'
os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
