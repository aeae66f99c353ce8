"""What defines an experiment, and where it came from (ROS-free).

A results folder holds one experiment. ``experiment.yaml`` records its *definition* (the design's
runs, the setpoint, the trial length, the rig, and the controller's and the plant's parameters):
a rerun into the same folder resumes only if its definition is the same, and refuses otherwise,
saying what differs. The file also records each session's *provenance* (start time, git commit,
package versions, host), which may change between sessions without refusing a resume.
"""

from __future__ import annotations

import datetime
import importlib.metadata
import math
import os
import platform
import subprocess
from pathlib import Path

import yaml

DEFINITION_FILE = 'experiment.yaml'
DISTRIBUTIONS = ('numpy', 'scipy', 'numba', 'pandas', 'statsmodels', 'pyDOE3', 'mcap',
                 'mcap-ros2-support', 'matplotlib', 'scikit-fuzzy')
ROS_PACKAGES = ('pneu_runtime', 'pneu_contract', 'pneu_plant', 'pneu_fuzzy_controller',
                'pneu_recording', 'pneu_analysis', 'pneu_offline', 'pneu_experiment',
                'pneu_bringup')


class DefinitionMismatchError(ValueError):
    """A results folder holds a different experiment."""


def definition(design, setpoint: float, duration: float, rig: str, controller: dict,
               plant: dict | None) -> dict:
    """The definition of an experiment: what must match for a resume.

    ``design``: a ``pneu_analysis.design.Design``; ``controller``/``plant``: parameter name ->
    value (``plant`` None on a physical rig: its settings are the operator's).
    """
    runs = [{'trial': int(row['trial']), **{f.name: float(row[f.name]) for f in design.factors}}
            for _, row in design.runs.iterrows()]
    return {
        'rig': rig,
        'setpoint': float(setpoint),
        'duration': float(duration),
        'factors': [{'name': f.name, 'parameter': f.parameter, 'unit': f.unit,
                     'levels': [f.low, f.centre, f.high]} for f in design.factors],
        'runs': runs,
        'controller': dict(sorted(controller.items())),
        'plant': None if plant is None else dict(sorted(plant.items())),
    }


def differences(old: dict, new: dict, prefix: str = '') -> list[str]:
    """Human-readable differences between two definitions ('setpoint: 0.1 -> 0.12')."""
    found = []
    for key in sorted(set(old) | set(new), key=str):
        a, b = old.get(key), new.get(key)
        name = f'{prefix}{key}'
        if isinstance(a, dict) and isinstance(b, dict):
            found += differences(a, b, name + '.')
        elif key == 'runs' and a != b:
            found.append(f'runs: {_runs_difference(a or [], b or [])}')
        elif not _same(a, b):
            found.append(f'{name}: {a!r} -> {b!r}')
    return found


def _runs_difference(old: list, new: list) -> str:
    if len(old) != len(new):
        return f'{len(old)} runs -> {len(new)} runs'
    changed = [o['trial'] for o, n in zip(old, new, strict=True) if not _same(o, n)]
    return f'trial(s) {changed} differ'


def _same(a, b) -> bool:
    if isinstance(a, float) and isinstance(b, float):
        return a == b or (math.isnan(a) and math.isnan(b))
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, dict) and isinstance(b, dict):
        return set(a) == set(b) and all(_same(a[k], b[k]) for k in a)
    return a == b


def provenance(repository: Path | None = None) -> dict:
    """This session's start time (UTC), git commit, package versions and host."""
    versions = {}
    for name in DISTRIBUTIONS:
        try:
            versions[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            versions[name] = None
    for name in ROS_PACKAGES:
        versions[name] = _ros_package_version(name)
    return {'started': datetime.datetime.now(datetime.UTC).isoformat(timespec='seconds'),
            'git_commit': _git_commit(repository), 'versions': versions,
            'host': platform.node(), 'python': platform.python_version(),
            'ros_distro': os.environ.get('ROS_DISTRO')}


def _ros_package_version(name: str) -> str | None:
    try:
        import xml.etree.ElementTree as ElementTree

        from ament_index_python.packages import get_package_share_directory

        manifest = Path(get_package_share_directory(name)) / 'package.xml'
        return ElementTree.parse(manifest).getroot().findtext('version')
    except (ImportError, LookupError, OSError, ValueError):
        return None


def _git_commit(repository: Path | None) -> str | None:
    """The commit of the checkout the code runs from (PNEU_RIG_GIT_COMMIT when there is no
    checkout, as in the container, whose build bakes it in)."""
    if os.environ.get('PNEU_RIG_GIT_COMMIT'):
        return os.environ['PNEU_RIG_GIT_COMMIT']
    where = repository or Path(__file__).resolve().parent
    try:
        result = subprocess.run(['git', '-C', str(where), 'rev-parse', 'HEAD'],
                                capture_output=True, text=True, timeout=5)
    except (OSError, subprocess.TimeoutExpired):
        return None
    if result.returncode != 0:
        return None
    try:
        dirty = subprocess.run(['git', '-C', str(where), 'status', '--porcelain',
                                '--untracked-files=no'], capture_output=True, text=True,
                               timeout=5).stdout.strip()
    except (OSError, subprocess.TimeoutExpired):
        dirty = ''
    return result.stdout.strip() + ('-dirty' if dirty else '')


def open_run(results: Path, new_definition: dict, has_trials: bool) -> dict:
    """Check ``results``/experiment.yaml against ``new_definition`` and add this session.

    A folder without the file but with trials from before is refused too (its definition is
    unknown). Returns the file's content; raises DefinitionMismatchError with what differs.
    """
    path = results / DEFINITION_FILE
    if path.exists():
        try:
            document = yaml.safe_load(path.read_text()) or {}
        except (OSError, yaml.YAMLError) as error:
            raise DefinitionMismatchError(f'{path}: cannot read the experiment definition: '
                                     f'{error}') from None
        found = differences(document.get('definition', {}), new_definition)
        if found:
            raise DefinitionMismatchError(
                f'{results} holds a different experiment ({"; ".join(found[:5])}'
                f'{"; ..." if len(found) > 5 else ""}): give a new results_dir, or remove '
                f'{results} to start afresh')
    elif has_trials:
        raise DefinitionMismatchError(f'{results} has trials but no {DEFINITION_FILE}: its '
                                 'experiment is unknown; give a new results_dir')
    else:
        document = {'definition': new_definition, 'sessions': []}
    document.setdefault('sessions', []).append(provenance())
    results.mkdir(parents=True, exist_ok=True)
    scratch = path.with_suffix('.yaml.tmp')
    scratch.write_text(yaml.safe_dump(document, sort_keys=False))
    os.replace(scratch, path)
    return document


def fis_digest(fis_file: str) -> str:
    """SHA-256 of the controller's FIS file (the packaged one for ''): a resume must use the
    same fuzzy system, not just the same path; ValueError naming the file if it is unreadable."""
    import hashlib

    if fis_file:
        path = Path(fis_file)
    else:
        from pneu_fuzzy_controller.fuzzy_pd import DEFAULT_FIS, config_path

        path = config_path(DEFAULT_FIS)
    try:
        return hashlib.sha256(path.read_bytes()).hexdigest()
    except OSError as error:
        raise ValueError(f'fis_file = {fis_file!r}: cannot read it ({error.strerror})') from None


def has_rows(path: Path) -> bool:
    """True when a trials table holds any row (finished or not)."""
    try:
        with path.open(newline='') as stream:
            return sum(1 for line in stream if line.strip()) > 1
    except OSError:
        return False


def write_ros_parameters(path: Path, values: dict) -> None:
    """``values`` as a ROS 2 params file for every node (``/**``)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump({'/**': {'ros__parameters': values}}, sort_keys=False))
