"""The launch file parses and starts the rig's three executables (the whole check, against the
installed packages and the container, is tests/test_launch.py)."""

import xml.etree.ElementTree as ElementTree
from pathlib import Path

LAUNCH = Path(__file__).resolve().parent.parent / 'launch' / 'rig.launch.xml'


def test_the_launch_file_starts_plant_controller_and_experiment():
    nodes = ElementTree.parse(LAUNCH).getroot().findall('node')
    assert {(n.get('pkg'), n.get('exec')) for n in nodes} == {
        ('pneu_plant', 'plant'), ('pneu_fuzzy_controller', 'controller'),
        ('pneu_experiment', 'experiment')}
