"""The tools that ``pneu_experiment`` held until 0.2, under their old names for one release:
each says on stderr where the tool lives now and runs it there."""

from __future__ import annotations

import sys


def _moved(package: str, module: str, executable: str, args=None) -> int:
    import importlib

    print(f'note: `ros2 run pneu_experiment {executable}` is now `ros2 run {package} '
          f'{executable}`; the old name goes in the next release', file=sys.stderr)
    return importlib.import_module(f'{package}.{module}').main(args)


def analyze(args=None) -> int:
    return _moved('pneu_analysis', 'analyze', 'analyze', args)


def batch(args=None) -> int:
    return _moved('pneu_offline', 'batch', 'batch', args)


def calibrate(args=None) -> int:
    return _moved('pneu_offline', 'calibration.cli', 'calibrate', args)


def check_driver(args=None) -> int:
    return _moved('pneu_contract', 'check_driver', 'check_driver', args)
