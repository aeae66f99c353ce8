"""The packaging: the package manifests against the imports and rosdep, colcon's test
registration (one package really built and tested), and the container's files, statically (the
PyPI image is built and run by `make image-test`, docs/container.md; the ros:jazzy-ros-base
image only here).

The saved lists the checks use, each with its source in its header:
docker/upstream_keys.yaml (rosdistro's Jazzy packages and rosdep keys), rosdep/pneu_rig.yaml (our
own keys), docker/apt_python.txt (the Python the image has from apt), requirements.lock.
"""

import ast
import fnmatch
import importlib.metadata
import importlib.util
import os
import re
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ElementTree
from pathlib import Path

import pytest
import yaml
from packaging.markers import default_environment
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

ROOT = Path(__file__).resolve().parent.parent
SRC = ROOT / 'src'
DOCKER = ROOT / 'docker'
PACKAGES = sorted(p.name for p in SRC.iterdir() if (p / 'package.xml').is_file())
UPSTREAM = yaml.safe_load((DOCKER / 'upstream_keys.yaml').read_text())
OWN_KEYS = yaml.safe_load((ROOT / 'rosdep' / 'pneu_rig.yaml').read_text())
ROS_PACKAGES = {name for repo in UPSTREAM['ros_packages'].values() for name in repo['packages']}
ROSDEP_KEYS = UPSTREAM['rosdep_keys']
DOCKERFILE = (DOCKER / 'Dockerfile').read_text()
# The container's Python: noble's interpreter, for the requirement markers.
CONTAINER_PYTHON = {**default_environment(), 'python_version': '3.12',
                    'python_full_version': '3.12.3', 'extra': ''}

# Third-party import name -> (rosdep key, PyPI distribution). A new import needs a row here, a
# manifest entry, and (if the container does not have it) a pin in docker/requirements.txt.
PYTHON_IMPORTS = {
    'dask': ('python3-dask-pip', 'dask'),
    'distributed': ('python3-distributed-pip', 'distributed'),
    'matplotlib': ('python3-matplotlib', 'matplotlib'),
    'mcap': ('python3-mcap-pip', 'mcap'),
    'mcap_ros2': ('python3-mcap-ros2-support-pip', 'mcap-ros2-support'),
    'numba': ('python3-numba-pip', 'numba'),
    'numpy': ('python3-numpy', 'numpy'),
    'pandas': ('python3-pandas', 'pandas'),
    'pyarrow': ('python3-pyarrow-pip', 'pyarrow'),
    'pyDOE3': ('python3-pydoe3-pip', 'pyDOE3'),
    'pytest': ('python3-pytest', 'pytest'),
    'scipy': ('python3-scipy', 'scipy'),
    'SALib': ('python3-salib-pip', 'SALib'),
    'skfuzzy': ('python3-scikit-fuzzy-pip', 'scikit-fuzzy'),
    'statsmodels': ('python3-statsmodels-pip', 'statsmodels'),
    'yaml': ('python3-yaml', 'PyYAML'),
}
# What a wheel imports without declaring it (scikit-fuzzy 0.5).
UNDECLARED_REQUIREMENTS = {'scikit-fuzzy': ('networkx', 'packaging')}
# Manifest keys that are no import: rig.launch.xml needs ros2 launch and its XML front end.
NOT_IMPORTED = {'pneu_bringup': {'launch_ros', 'launch_xml', 'ros2launch', 'pneu_plant',
                                 'pneu_fuzzy_controller', 'pneu_experiment'}}


# -- helpers (tests/test_launch.py uses them too) ----------------------------------------------

def manifest(package: str) -> dict:
    """{dependency tag: [keys]} of src/<package>/package.xml."""
    root = ElementTree.parse(SRC / package / 'package.xml').getroot()
    found = {}
    for element in root:
        if element.tag.endswith('depend'):
            found.setdefault(element.tag, []).append(element.text.strip())
    return found


def run_keys(package: str) -> set:
    deps = manifest(package)
    return set(deps.get('exec_depend', []) + deps.get('depend', []))


def all_keys(package: str) -> set:
    return run_keys(package) | set(manifest(package).get('test_depend', []))


def setup_call(package: str) -> ast.Call:
    tree = ast.parse((SRC / package / 'setup.py').read_text())
    calls = [node for node in ast.walk(tree) if isinstance(node, ast.Call)
             and getattr(node.func, 'id', None) == 'setup']
    assert len(calls) == 1, f'{package}/setup.py: one setup() call expected'
    return calls[0]


def setup_keyword(package: str, name: str):
    """The value of setup(name=...) in src/<package>/setup.py, evaluated (package_name and
    glob() resolved); None if absent."""
    for keyword in setup_call(package).keywords:
        if keyword.arg == name:
            return _evaluate(keyword.value, package)
    return None


def _evaluate(node, package):
    if isinstance(node, ast.Constant):
        return node.value
    if isinstance(node, ast.Name) and node.id == 'package_name':
        return package
    if isinstance(node, ast.BinOp) and isinstance(node.op, ast.Add):
        return _evaluate(node.left, package) + _evaluate(node.right, package)
    if isinstance(node, (ast.List, ast.Tuple)):
        return [_evaluate(item, package) for item in node.elts]
    if isinstance(node, ast.Dict):
        return {_evaluate(k, package): _evaluate(v, package)
                for k, v in zip(node.keys, node.values, strict=True)}
    if isinstance(node, ast.Call) and getattr(node.func, 'id', None) == 'glob':
        pattern = _evaluate(node.args[0], package)
        return sorted(str(p.relative_to(SRC / package)) for p in (SRC / package).glob(pattern))
    raise AssertionError(f'{package}/setup.py: cannot read {ast.unparse(node)}')


def console_scripts() -> set:
    """(package, executable) of every console_scripts entry point of the workspace."""
    found = set()
    for package in PACKAGES:
        for entry in (setup_keyword(package, 'entry_points') or {}).get('console_scripts', []):
            found.add((package, entry.split('=')[0].strip()))
    return found


def installed_files(package: str) -> dict:
    """{path under the install prefix: source file} that setup.py's data_files install."""
    return {f'{destination}/{Path(source).name}': SRC / package / source
            for destination, sources in setup_keyword(package, 'data_files')
            for source in sources}


def imports(files) -> set:
    """Top-level names of the absolute imports in the files (function-level ones too)."""
    found = set()
    for path in files:
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                found |= {alias.name.split('.')[0] for alias in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0:
                found.add(node.module.split('.')[0])
    return found - set(sys.stdlib_module_names)


def key_of(module: str) -> str:
    """The manifest key that provides an import."""
    if module in PACKAGES or module in ROS_PACKAGES:
        return module
    assert module in PYTHON_IMPORTS, (
        f'no rosdep key known for `import {module}`: add it to PYTHON_IMPORTS with the key '
        '(docker/upstream_keys.yaml or rosdep/pneu_rig.yaml) and its PyPI distribution')
    return PYTHON_IMPORTS[module][0]


def pins(path: Path) -> dict:
    """{canonical name: version} of a file of name==version lines (comments allowed)."""
    found = {}
    for line in path.read_text().splitlines():
        line = line.split('#', 1)[0].strip()
        if line:
            name, version = line.split('==')
            found[canonicalize_name(name)] = version
    return found


def apt_install_names() -> list:
    """Every package the `apt-get install` commands of the Dockerfile's noble stage (deps-ros)
    name."""
    stage = DOCKERFILE.split(' AS deps-ros\n', 1)[1].split('\nFROM ', 1)[0]
    text = stage.replace('\\\n', ' ')
    names = []
    for command in re.findall(r'apt-get install ([^&\n]*)', text):
        names += [token for token in command.split() if not token.startswith('-')]
    return names


def copy_sources() -> list:
    """The build-context paths of every COPY in the Dockerfile."""
    sources = []
    for line in DOCKERFILE.splitlines():
        if line.startswith('COPY '):
            words = [w for w in line.split()[1:] if not w.startswith('--')]
            sources += words[:-1]
    return sources


# -- the manifests ---------------------------------------------------------------------------

@pytest.mark.parametrize('package', PACKAGES)
def test_every_manifest_key_resolves(package):
    """Each key is a Jazzy package, a rosdep key with a noble resolution, a package of this
    workspace or one of our own keys: `rosdep install` can resolve all of them."""
    for tag, keys in manifest(package).items():
        for key in keys:
            if key in ROSDEP_KEYS:
                assert ROSDEP_KEYS[key] is not None, (
                    f'{package}: <{tag}>{key}: rosdep has no noble resolution for it; use a key '
                    'of rosdep/pneu_rig.yaml')
                continue
            assert key in ROS_PACKAGES or key in PACKAGES or key in OWN_KEYS, (
                f'{package}: <{tag}>{key} is neither a Jazzy package nor a rosdep key '
                '(docker/upstream_keys.yaml) nor ours (rosdep/pneu_rig.yaml)')


@pytest.mark.parametrize('part', ['run', 'test'])
@pytest.mark.parametrize('package', PACKAGES)
def test_every_import_is_declared(package, part):
    """Modules need exec_depends for what they import; tests may also use test_depends."""
    if part == 'run':
        files, declared = (SRC / package / package).rglob('*.py'), run_keys(package)
    else:
        files, declared = (SRC / package / 'test').glob('*.py'), all_keys(package)
    for module in sorted(imports(files) - {package}):
        assert key_of(module) in declared, (
            f'{package} ({part}) imports {module} but its package.xml lacks {key_of(module)}')


@pytest.mark.parametrize('package', PACKAGES)
def test_every_run_time_key_is_imported(package):
    """No dead exec_depend: each is imported by the package's modules (or listed as used
    otherwise, in NOT_IMPORTED)."""
    used = {key_of(m) for m in imports((SRC / package / package).rglob('*.py')) - {package}}
    unused = run_keys(package) - used - NOT_IMPORTED.get(package, set())
    assert not unused, f'{package}: exec_depend on {sorted(unused)}, which it does not import'


def test_own_rosdep_keys_are_needed_and_pip():
    used = set().union(*(all_keys(p) for p in PACKAGES))
    distributions = {key: dist for key, dist in PYTHON_IMPORTS.values()}
    for key, rule in OWN_KEYS.items():
        assert key in used, f'rosdep/pneu_rig.yaml: {key} is used by no package.xml'
        assert not ROSDEP_KEYS.get(key), f'{key} is an upstream key: use rosdistro\'s'
        assert key in distributions, f'{key}: no import in PYTHON_IMPORTS provides it'
        for platform in ('debian', 'ubuntu'):
            packages = rule[platform]['pip']['packages']
            assert packages[0] == distributions[key], (key, platform, packages)


@pytest.mark.parametrize('package', PACKAGES)
def test_colcon_runs_the_package_tests(package):
    """colcon test runs pytest only for a setup.py that declares it as a test dependency."""
    assert 'pytest' in (setup_keyword(package, 'extras_require') or {}).get('test', [])
    assert 'python3-pytest' in manifest(package).get('test_depend', [])
    assert list((SRC / package / 'test').glob('test_*.py')), f'{package} has no test/test_*.py'


@pytest.mark.slow
def test_colcon_test_counts_the_tests_of_a_package(tmp_path):
    """colcon build + test of pneu_contract into a scratch base: colcon test-result counts every
    test pytest collects there, none failing."""
    colcon = shutil.which('colcon') or str(Path(sys.executable).with_name('colcon'))
    bases = ['--build-base', str(tmp_path / 'build'), '--install-base', str(tmp_path / 'install')]
    common = [colcon, '--log-base', str(tmp_path / 'log')]
    select = ['--base-paths', str(SRC), '--packages-select', 'pneu_contract']
    for verb in (['build'], ['test', '--event-handlers', 'console_direct-']):
        result = subprocess.run(common + verb + select + bases, capture_output=True, text=True,
                                timeout=300, cwd=tmp_path)
        assert result.returncode == 0, result.stdout + result.stderr
    result = subprocess.run(common + ['test-result', '--all', '--test-result-base',
                                      str(tmp_path / 'build')],
                            capture_output=True, text=True, timeout=60, cwd=tmp_path)
    summary = re.search(r'Summary: (\d+) tests, (\d+) errors, (\d+) failures, (\d+) skipped',
                        result.stdout)
    assert summary, result.stdout + result.stderr
    tests, errors, failures, _ = (int(n) for n in summary.groups())
    collected = subprocess.run([sys.executable, '-m', 'pytest', '--collect-only', '-q',
                                '-p', 'no:cacheprovider', str(SRC / 'pneu_contract' / 'test')],
                               capture_output=True, text=True, timeout=120, cwd=ROOT)
    expected = re.search(r'(\d+) tests? collected', collected.stdout)
    assert expected, collected.stdout + collected.stderr
    assert tests == int(expected.group(1)) > 0 and errors == failures == 0, result.stdout


# -- the container's Python ------------------------------------------------------------------

CONTAINER_PINS = pins(DOCKER / 'requirements.txt')
APT_PYTHON = pins(DOCKER / 'apt_python.txt')


def test_container_pins_equal_the_lock():
    lock = pins(ROOT / 'requirements.lock')
    for name, version in CONTAINER_PINS.items():
        assert lock.get(name) == version, f'docker/requirements.txt: {name}=={version}, lock ' \
                                          f'{lock.get(name)}'
        assert not name.startswith('ros-'), f'{name}: ROS comes from apt in the container'


def test_container_pins_do_not_fight_apt():
    """pip must not install again what the image has from apt, unless at apt's very version."""
    for name, version in CONTAINER_PINS.items():
        if name in APT_PYTHON:
            assert APT_PYTHON[name] == version, (
                f'docker/requirements.txt pins {name}=={version} but the image has '
                f'{APT_PYTHON[name]} from apt (docker/apt_python.txt): drop the pin')


def test_container_pins_are_exactly_what_the_packages_need():
    """With pip --no-deps nothing may be missing and nothing extra: the pins are the dependency
    closure of the packages' imports less what comes from apt (with its own dependencies), and
    apt's versions meet every specifier. Requirements are read from the host venv's copies,
    which are the lock's versions."""
    wanted = {canonicalize_name(PYTHON_IMPORTS[m][1]) for p in PACKAGES
              for m in imports((SRC / p).rglob('*.py')) if m in PYTHON_IMPORTS}
    closure, stack = {}, sorted(wanted - set(APT_PYTHON))
    while stack:
        name = stack.pop()
        if name in closure:
            continue
        dist = importlib.metadata.distribution(name)
        closure[name] = dist.version
        requirements = [Requirement(r) for r in dist.requires or []]
        requirements += [Requirement(r) for r in UNDECLARED_REQUIREMENTS.get(name, ())]
        for requirement in requirements:
            if requirement.marker and not requirement.marker.evaluate(CONTAINER_PYTHON):
                continue
            dependency = canonicalize_name(requirement.name)
            if dependency not in APT_PYTHON:
                stack.append(dependency)
            elif APT_PYTHON[dependency] != '*':
                assert requirement.specifier.contains(APT_PYTHON[dependency]), (
                    f'{name} requires {requirement}; apt has {APT_PYTHON[dependency]}')
    assert CONTAINER_PINS == closure


def _check_venv():
    spec = importlib.util.spec_from_file_location('check_venv', DOCKER / 'check_venv.py')
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _dist(site: Path, name: str, version: str, *requires: str) -> None:
    info = site / f'{name}-{version}.dist-info'
    info.mkdir(parents=True)
    lines = ['Metadata-Version: 2.1', f'Name: {name}', f'Version: {version}']
    (info / 'METADATA').write_text('\n'.join(lines + [f'Requires-Dist: {r}' for r in requires])
                                   + '\n')


@pytest.mark.parametrize('layout, problem', [
    pytest.param({'venv': [('scipy', '1.17.1', 'numpy>=1.26.4')], 'apt': [('numpy', '1.26.4')]},
                 None, id='clean'),
    pytest.param({'venv': [('packaging', '26.4')], 'apt': [('packaging', '24.0')]},
                 'shadowing 24.0', id='shadows-apt'),
    pytest.param({'venv': [('scipy', '1.17.1', 'numpy>=2')], 'apt': [('numpy', '1.26.4')]},
                 'requires numpy>=2: found 1.26.4', id='apt-too-old'),
    pytest.param({'venv': [('pandas', '3.0.6', 'tzdata')], 'apt': []},
                 'installed by neither pip nor apt', id='missing'),
    pytest.param({'venv': [('scipy', '1.11.4')], 'apt': []},
                 'pinned but the venv has 1.11.4', id='wrong-version'),
])
def test_check_venv_finds_what_fights_apt(tmp_path, layout, problem):
    check_venv = _check_venv()
    for where, dists in layout.items():
        for dist in dists:
            _dist(tmp_path / where, *dist)
        (tmp_path / where).mkdir(exist_ok=True)
    found = check_venv.installed(importlib.metadata.distributions(
        path=[str(tmp_path / 'venv'), str(tmp_path / 'apt')]))
    pinned = {'scipy': '1.17.1'} if 'scipy' in found else {}
    issues = check_venv.problems(found, tmp_path / 'venv', pinned)
    if problem is None:
        assert issues == []
    else:
        assert len(issues) == 1 and problem in issues[0], issues


@pytest.mark.slow
def test_numba_warm_up_compiles_and_reloads_every_cached_function(tmp_path):
    """tools/warm_numba.py against a copy of the packages: it compiles every cache=True
    function into the copy's __pycache__, and a second process loads them all from there."""
    for package in PACKAGES:
        shutil.copytree(SRC / package / package, tmp_path / package,
                        ignore=shutil.ignore_patterns('__pycache__'))
        if (SRC / package / 'config').is_dir():  # where pneu_runtime.resources looks first
            shutil.copytree(SRC / package / 'config', tmp_path / 'config', dirs_exist_ok=True)
    env = {**os.environ, 'PYTHONPATH': str(tmp_path)}
    for argv in ([], ['--verify']):
        result = subprocess.run([sys.executable, str(ROOT / 'tools' / 'warm_numba.py'), *argv],
                                capture_output=True, text=True, timeout=600, env=env,
                                cwd=tmp_path)
        assert result.returncode == 0, result.stdout + result.stderr
    assert list((tmp_path / 'pneu_plant' / '__pycache__').glob('kernel.tick-*.nbi'))


# -- the image -------------------------------------------------------------------------------

def test_every_apt_package_is_a_jazzy_or_noble_package():
    noble = {name for resolution in ROSDEP_KEYS.values() if resolution for name in resolution}
    names = apt_install_names()
    assert names
    for name in names:
        if name.startswith('ros-jazzy-'):
            assert name[len('ros-jazzy-'):].replace('-', '_') in ROS_PACKAGES, (
                f'{name}: no such package in Jazzy (docker/upstream_keys.yaml ros_packages)')
        else:
            assert name in noble, f'{name}: not the noble resolution of a rosdep key ' \
                                  '(docker/upstream_keys.yaml rosdep_keys)'


def test_image_has_every_dependency_of_the_manifests():
    """Each ROS key is apt-installed; each Python key comes from apt or from a pin."""
    apt = set(apt_install_names())
    by_key = {key: dist for key, dist in PYTHON_IMPORTS.values()}
    for package in PACKAGES:
        for key in all_keys(package) - set(PACKAGES):
            if key in ROS_PACKAGES:
                assert f'ros-jazzy-{key.replace("_", "-")}' in apt, (package, key)
                continue
            assert key in by_key, f'{package}: {key} is in no row of PYTHON_IMPORTS'
            dist = canonicalize_name(by_key[key])
            from_apt = key in ROSDEP_KEYS and set(ROSDEP_KEYS[key]) <= apt and dist in APT_PYTHON
            assert from_apt or dist in CONTAINER_PINS, (
                f'{package}: {key} ({dist}) is neither apt-installed nor pinned')


def _context_excludes(path: str) -> bool:
    """Whether .dockerignore leaves `path` (relative, '/'-separated) out of the build context:
    the last matching pattern decides, `!` re-includes, and a folder's rule covers its files."""
    excluded = False
    for line in (ROOT / '.dockerignore').read_text().splitlines():
        line = line.strip()
        if not line or line.startswith('#'):
            continue
        negate = line.startswith('!')
        pattern = line.lstrip('!').rstrip('/')
        parts = path.split('/')
        prefixes = ['/'.join(parts[:i]) for i in range(1, len(parts) + 1)]
        candidates = [pattern, pattern.replace('**/', '')] if pattern.startswith('**/') \
            else [pattern]
        if any(fnmatch.fnmatchcase(prefix, candidate) or
               (candidate != pattern and fnmatch.fnmatchcase(prefix.split('/')[-1], candidate))
               for prefix in prefixes for candidate in candidates):
            excluded = not negate
    return excluded


def test_every_copy_source_exists_and_is_in_the_build_context():
    sources = copy_sources()
    assert sources
    for source in sources:
        assert (ROOT / source).exists(), source
        assert not _context_excludes(source.rstrip('/')), f'.dockerignore leaves out {source}'
        for path in (ROOT / source).rglob('*') if (ROOT / source).is_dir() else ():
            relative = path.relative_to(ROOT).as_posix()
            if '__pycache__' not in relative and not relative.endswith('.pyc'):
                assert not _context_excludes(relative), f'.dockerignore leaves out {relative}'


@pytest.mark.parametrize('path', ['.venv/bin/python', '.git/HEAD', 'ros2_ws/build/x',
                                  'ros2_ws/install/setup.bash', 'ros2_ws/log/latest',
                                  'results/trials.csv', 'src/pneu_plant/pneu_plant/__pycache__/x',
                                  'src/pneu_plant/pneu_plant/kernel.cpython-311.pyc',
                                  '.pytest_cache/v', 'bench/out/x'])
def test_build_context_leaves_out(path):
    assert _context_excludes(path)


def test_image_builds_runs_and_warms_as_the_same_user():
    """The numba cache must be written by the user the container runs as (numba uses the
    install tree's __pycache__ only if that user may write it)."""
    build_and_warm = DOCKERFILE.index('warm_numba.py --verify')
    users = [(m.start(), m.group(1)) for m in re.finditer(r'^USER (\S+)$', DOCKERFILE, re.M)]
    assert users and users[-1][1] == 'rig' and users[-1][0] < build_and_warm
    assert DOCKERFILE.index('build --event-handlers') > users[-1][0]
    assert 'venv --system-site-packages' in DOCKERFILE
    # colcon on PATH is apt's, run by the venv's interpreter (shebangs, colcon test's pytest)
    assert 'COPY --chmod=0755 docker/colcon /opt/pneu-venv/bin/colcon' in DOCKERFILE
    assert 'ENV PATH="$VIRTUAL_ENV/bin:$PATH"' in DOCKERFILE
    assert 'exec /opt/pneu-venv/bin/python3 /usr/bin/colcon "$@"' in (DOCKER / 'colcon').read_text()
    instructions = '\n'.join(line for line in DOCKERFILE.splitlines() if not line.startswith('#'))
    assert '--break-system-packages' not in instructions
    assert '--no-deps' in instructions and 'check_venv.py' in instructions


def test_every_ros2_run_in_compose_dockerfile_and_readme_names_an_entry_point():
    compose = yaml.safe_load((DOCKER / 'compose.yaml').read_text())
    commands = [' '.join(service['command']) for service in compose['services'].values()]
    commands += re.findall(r'ros2 run \S+ [\w.-]+', (ROOT / 'README.md').read_text())
    commands += re.findall(r'ros2 run \S+ \S+', DOCKERFILE)
    declared = console_scripts()
    assert commands
    for command in commands:
        package, executable = re.search(r'ros2 run (\S+) (\S+)', command).groups()
        assert (package, executable) in declared, command


def test_compose_starts_the_experiment_once_the_plant_is_active():
    compose = yaml.safe_load((DOCKER / 'compose.yaml').read_text())
    services = compose['services']
    assert services['experiment']['depends_on']['plant']['condition'] == 'service_healthy'
    probe = services['plant']['healthcheck']['test']
    assert probe[0] == 'CMD' and probe[1] == '/usr/local/bin/healthcheck.sh'
    assert 'docker/healthcheck.sh' in copy_sources()
    assert 'ros-jazzy-ros2lifecycle' in apt_install_names()  # `ros2 lifecycle get`
    script = (DOCKER / 'healthcheck.sh').read_text()
    assert 'ros2 lifecycle get' in script and 'active' in script
