"""The container image's build and run files, statically: the Dockerfile's two dependency stages
and their shared stage, docker/image_test.sh (make image-test, which builds the PyPI image with
podman and runs the graph in it for real), and docker/check_run.py (its check of the results).
The image itself is built and run by make image-test, not here: make test needs no engine."""

import importlib.util
import re
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
DOCKER = ROOT / 'docker'
DOCKERFILE = (DOCKER / 'Dockerfile').read_text()
IMAGE_TEST = (DOCKER / 'image_test.sh').read_text()


def stages() -> dict:
    """{stage name: its instructions' text} of the Dockerfile."""
    found = {}
    for match in re.finditer(r'^FROM (\S+) AS (\S+)\n(.*?)(?=^FROM |\Z)', DOCKERFILE, re.M | re.S):
        found[match.group(2)] = match.group(1) + '\n' + match.group(3)
    return found


def test_one_dockerfile_two_dependency_stages_one_shared_stage():
    found = stages()
    assert list(found) == ['deps-ros', 'deps-pypi', 'rig']
    assert found['deps-ros'].startswith('${ROS_BASE}\n')
    assert found['deps-pypi'].startswith('${PYPI_BASE}\n')
    assert found['rig'].startswith('deps-${DEPS}\n')
    # The default stays the upstream ROS image; CI passes DEPS=pypi.
    assert re.search(r'^ARG DEPS=ros$', DOCKERFILE, re.M)
    assert re.search(r'^ARG ROS_BASE=ros:jazzy-ros-base$', DOCKERFILE, re.M)
    assert '--build-arg DEPS=pypi' in IMAGE_TEST


def test_pypi_stage_installs_exactly_the_lock_from_the_wheelhouse():
    pypi = stages()['deps-pypi']
    assert 'from=wheelhouse' in pypi and '--no-index' in pypi
    assert '-r /wheelhouse/requirements.lock' in pypi and 'pip check' in pypi
    assert '--system-site-packages' not in pypi  # a plain venv, as on the host
    assert 'COPY --chmod=0755 tools/bin/ros2 /opt/pneu-venv/bin/ros2' in pypi
    assert 'ENV AMENT_PREFIX_PATH=/opt/pneu-venv' in pypi
    # The wheelhouse holds the lock it was made from, keyed by the lock's hash.
    assert 'sha256sum requirements.lock' in IMAGE_TEST
    assert 'cp requirements.lock "$WHEELHOUSE.tmp/"' in IMAGE_TEST


@pytest.mark.parametrize('stage', ['deps-ros', 'deps-pypi'])
def test_each_dependency_stage_says_what_to_source(stage):
    assert re.search(r'^ENV ROS_SETUP=\S+$', stages()[stage], re.M), stage


@pytest.mark.parametrize('script', ['entrypoint.sh', 'healthcheck.sh'])
def test_scripts_source_the_stage_s_ros(script):
    text = (DOCKER / script).read_text()
    assert 'source "$ROS_SETUP"' in text and '/opt/ros/jazzy/setup.bash\n' not in text


def test_shared_stage_builds_with_the_stage_s_ros():
    rig = stages()['rig']
    assert 'RUN source "$ROS_SETUP"' in rig and 'colcon build' in rig
    assert 'warm_numba.py --verify' in rig


def test_image_test_script_parses():
    bash = shutil.which('bash')
    assert bash
    result = subprocess.run([bash, '-n', str(DOCKER / 'image_test.sh')], capture_output=True,
                            text=True, timeout=30)
    assert result.returncode == 0, result.stderr


@pytest.mark.parametrize('needle', [
    'trap cleanup EXIT',                        # containers removed however it ends
    '--runtime runc',                           # crun refuses this host's hybrid cgroups
    '--ulimit nproc=32768:32768',               # podman's default ulimits fail here
    'FASTDDS_BUILTIN_TRANSPORTS=UDPv4',         # as tests/conftest.py: UDP only
    'ROS_STATIC_PEERS=127.0.0.1',
    '--network host',
    '--ulimit rtprio=90:90',                    # compose's rtprio for plant and controller
    '--cpuset-cpus 1',
    'NUMBA_DEBUG_CACHE=1',                      # the nodes' logs then say hit or compile
    "'SCHED_FIFO priority 10'",
    'colcon test',
    'docker/compose.yaml',                      # the node commands are compose's own
], ids=lambda needle: needle.strip("'").split('=')[0])
def test_image_test_does(needle):
    assert needle in IMAGE_TEST


def test_image_test_domain_is_outside_the_test_sessions():
    """tests/conftest.py takes 100-199 for sessions and 200-232 per test."""
    domain = int(re.search(r'DOMAIN=\$\{PNEU_IMAGE_DOMAIN:-(\d+)\}', IMAGE_TEST).group(1))
    assert not 100 <= domain <= 232 and not 100 <= domain - 1 <= 232  # colcon test: domain - 1


def test_ci_runs_the_image_test_after_make_test():
    lines = [line for line in (ROOT / '.ci' / 'run').read_text().splitlines()
             if line and not line.startswith('#')]
    assert lines.index('make image-test') > lines.index('make test')
    makefile = (ROOT / 'Makefile').read_text()
    assert re.search(r'^image-test:\n\tbash docker/image_test.sh$', makefile, re.M)
    assert re.search(r'^\.PHONY:.* image-test\b', makefile, re.M)


def _check_run():
    spec = importlib.util.spec_from_file_location('check_run', DOCKER / 'check_run.py')
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize('rows, expected', [
    (None, ['trials.csv: missing']),
    ('1,ok\n', ['1 trials, expected 2', '0 readable recordings, expected 2']),
    ('1,ok\n2,not_settled\n', ["trial 2: status 'not_settled'",
                               '0 readable recordings, expected 2']),
], ids=['no-table', 'a-trial-short', 'not-settled'])
def test_check_run_names_what_is_missing(tmp_path, rows, expected):
    if rows is not None:
        (tmp_path / 'trials.csv').write_text('trial,status\n' + rows)
    found = _check_run().problems(tmp_path, 2)
    assert len(found) == len(expected)
    for problem, text in zip(found, expected, strict=True):
        assert text in problem
