"""The container image's build and run files, statically: the Dockerfile's two dependency stages
and their shared stage, docker/image_test.sh (make image-test, which builds the PyPI image with
podman and runs the graph in it for real), and docker/check_run.py (its check of the results).
The image itself is built and run by make image-test, not here: make test needs no engine. Where
podman and the image are there, the broken-image check runs (image_test.sh --broken-image)."""

import importlib.util
import os
import re
import shutil
import signal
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


IMAGE = 'localhost/pneu-rig:pypi'


def _podman(*args) -> subprocess.CompletedProcess:
    return subprocess.run(['podman', '--runtime', 'runc', *args], capture_output=True, text=True,
                          timeout=60)


def _image_cached() -> bool:
    """podman is here and has the image (a podman that does not answer, e.g. waiting for its
    storage lock while another build runs, counts as not: the test is skipped, not an error)."""
    if shutil.which('podman') is None:
        return False
    try:
        return _podman('image', 'exists', IMAGE).returncode == 0
    except (OSError, subprocess.TimeoutExpired):
        return False


@pytest.mark.slow
@pytest.mark.skipif(not _image_cached(), reason=f'needs podman and the image {IMAGE} (make '
                    'image-test builds it)')
def test_a_broken_image_fails_with_the_container_s_own_error():
    """The graph on the image less a package of the rig's own: exit 1, the plant's traceback
    from the container on stderr, and neither the broken image nor a container left behind.
    About 10 s with the image cached."""
    with subprocess.Popen(['bash', str(DOCKER / 'image_test.sh'), '--broken-image'],
                          stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                          start_new_session=True) as process:
        try:
            out, err = process.communicate(timeout=120)
        except subprocess.TimeoutExpired:
            os.killpg(process.pid, signal.SIGTERM)  # the script's trap removes what it made
            try:
                out, err = process.communicate(timeout=60)
            except subprocess.TimeoutExpired:
                os.killpg(process.pid, signal.SIGKILL)
                out, err = process.communicate()
            pytest.fail(f'image_test.sh --broken-image took over 120 s:\n{out}\n{err}')
    assert process.returncode == 1, out + err
    assert "ModuleNotFoundError: No module named 'pneu_contract'" in err
    assert '/ws/install/pneu_plant/lib/pneu_plant/plant' in err  # the container's own traceback
    assert "image-test: FAILED: plant exited before 'plant up'" in err
    image, run = re.search(r'broken image (\S+) .*, run (\S+):', out).groups()
    assert _podman('image', 'exists', image).returncode == 1, f'{image} left behind'
    left = _podman('ps', '-aq', '--filter', f'label=pneu-image-test={run}').stdout.split()
    assert not left, f'containers left behind: {left}'


def _bench_container():
    spec = importlib.util.spec_from_file_location('bench_container',
                                                  ROOT / 'bench' / 'bench_container.py')
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _run(**changes) -> dict:
    run = {'status': 0, 'trials': 2, 'ok': 2, 'policies': {'plant': 'SCHED_FIFO'},
           'loop': {'answered': 0.9991, 'latency_p99_ms': 1.25, 'period_error_p99_ms': 0.5,
                    'skipped': 3},
           'cpu': {'plant': 400.0, 'controller': 260.0, 'experiment': 150.0, 'total': 810.0},
           'reported': {'plant': 430.0, 'controller': float('nan')}}
    return {**run, **changes}


@pytest.mark.parametrize('figures, expected', [
    ({'skip': 'no image localhost/pneu-rig:pypi'},
     ['- not measured: no image localhost/pneu-rig:pypi (`make image-test` installs podman '
      'and builds localhost/pneu-rig:pypi)']),
    ({'trials': 2, 'duration': 3.0, 'wall': 80.0, 'load_before': '1', 'load_after': '2',
      'container': _run(options='--cap-add SYS_NICE', plant_log_fifo=True), 'host': _run()},
     ['| 3 containers | 2/2 ok | SCHED_FIFO (log: SCHED_FIFO 10) | 99.910 % | 1.250 ms '
      '| 0.500 ms | 3 | 400 us | 260 us | 150 us | 430 us / - |',
      '| host | 2/2 ok | SCHED_FIFO | 99.910 % | 1.250 ms | 0.500 ms | 3 | 400 us | 260 us '
      '| 150 us | 430 us / - |']),
    ({'trials': 2, 'duration': 3.0, 'wall': 80.0, 'load_before': '1', 'load_after': '2',
      'container': {'error': 'RuntimeError: the plant did not start'}, 'host': _run()},
     ['| 3 containers | failed: RuntimeError: the plant did not start |']),
], ids=['skipped', 'both-runs', 'container-failed'])
def test_bench_container_lines(figures, expected):
    """bench/bench_container.py's page lines: one line saying what to run when skipped, else
    a row per run (exact text)."""
    found = _bench_container().lines(figures)
    if 'skip' in figures:
        assert found == expected
    for line in expected:
        assert any(row.startswith(line) for row in found), (line, found)
