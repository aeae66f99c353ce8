"""The architecture doc (docs/architecture.md) against the source: every import of our own
packages (top level and inside functions) follows the doc's table of allowed imports, the code
the doc calls ROS-free imports nothing from ROS (directly or through a module of ours), and no
module or class is over the size limits unless the doc lists it with a reason.

The checks read the source with ``ast`` (src/<pkg>/<pkg>/**/*.py), so they import nothing."""

from __future__ import annotations

import ast
import collections
import functools
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SRC = ROOT / 'src'
DOC = ROOT / 'docs' / 'architecture.md'
PACKAGES = sorted(p.name for p in SRC.iterdir() if (p / 'package.xml').exists())
MAX_MODULE_LINES = 500
MAX_CLASS_LINES = 300
# What counts as ROS: the client library, generated interfaces, the type support.
ROS_TOP_LEVEL = re.compile(r'^(rclpy|rosidl_\w+|rmw\w*|\w+_msgs|\w+_srvs|\w+_interfaces)$')


def section(title: str) -> str:
    """The text of the doc's ``## title`` section (up to the next ``## ``)."""
    match = re.search(rf'^## {re.escape(title)}\n(.*?)(?=^## |\Z)', DOC.read_text(),
                      re.S | re.M)
    assert match, f'{DOC.name} has no "## {title}" section'
    return match.group(1)


def table_rows(text: str) -> list[list[str]]:
    """The cells of each body row of the first Markdown table in ``text``."""
    lines = [line.strip() for line in text.splitlines() if line.strip().startswith('|')]
    return [[cell.strip() for cell in line.strip('|').split('|')] for line in lines[2:]]


def names(cell: str) -> list[str]:
    """The backticked names of a table cell."""
    return re.findall(r'`([\w.]+)`', cell)


def allowed_imports() -> dict:
    """{package: (packages it may import, {package: modules or names it is restricted to})}."""
    table = {}
    for row in table_rows(section('Allowed imports')):
        (package,), may, only = names(row[0]), names(row[1]), names(row[2])
        restricted = {}
        for item in only:
            restricted.setdefault(item.split('.')[0], []).append(item)
        table[package] = (set(may), restricted)
    return table


def modules(package: str) -> dict:
    """{dotted module name: file} of a package's code (not its tests)."""
    found = {}
    for path in sorted((SRC / package / package).rglob('*.py')):
        parts = path.relative_to(SRC / package).with_suffix('').parts
        found['.'.join(parts[:-1] if parts[-1] == '__init__' else parts)] = path
    return found


ALL_MODULES = {name: path for package in PACKAGES for name, path in modules(package).items()}


@functools.cache
def imports(path: Path) -> list[tuple[int, str]]:
    """(line, dotted target) of every absolute import in a file, wherever it is: ``import a.b``
    gives ``a.b``, ``from a.b import c`` gives ``a.b.c``, ``importlib.import_module('a.b')``
    gives ``a.b``."""
    found = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0:
            found += [(node.lineno, f'{node.module}.{alias.name}') for alias in node.names]
        elif (isinstance(node, ast.Call) and getattr(node.func, 'attr', None) == 'import_module'
              and node.args and isinstance(node.args[0], ast.Constant)):
            found.append((node.lineno, node.args[0].value))
    return found


def module_of(target: str) -> str | None:
    """The module of ours that importing ``target`` loads (the longest matching name)."""
    parts = target.split('.')
    for end in range(len(parts), 0, -1):
        if '.'.join(parts[:end]) in ALL_MODULES:
            return '.'.join(parts[:end])
    return None


def loaded(module: str) -> list[str]:
    """``module`` and the packages above it: importing it runs each one's ``__init__``."""
    parts = module.split('.')
    return ['.'.join(parts[:end]) for end in range(1, len(parts) + 1)]


def test_the_table_names_every_package_once():
    rows = [names(row[0]) for row in table_rows(section('Allowed imports'))]
    assert sorted(name for row in rows for name in row) == PACKAGES


def test_nothing_imports_the_experiment():
    table = allowed_imports()
    assert not [p for p, (may, _) in table.items() if 'pneu_experiment' in may]
    offenders = [f'{path.relative_to(ROOT)}:{line} imports {target}'
                 for package in PACKAGES if package != 'pneu_experiment'
                 for path in modules(package).values()
                 for line, target in imports(path) if target.split('.')[0] == 'pneu_experiment']
    assert not offenders, '\n'.join(offenders)


@pytest.mark.parametrize('package', PACKAGES, ids=PACKAGES)
def test_imports_follow_the_table(package):
    may, restricted = allowed_imports()[package]
    offenders = []
    for path in modules(package).values():
        for line, target in imports(path):
            top = target.split('.')[0]
            if not top.startswith('pneu_') or top == package:
                continue
            where = f'{path.relative_to(ROOT)}:{line} imports {target}'
            if top not in may:
                offenders.append(f'{where}: {package} may not import {top}')
            elif top in restricted and not any(
                    target == item or target.startswith(item + '.') for item in restricted[top]):
                offenders.append(f'{where}: only {", ".join(restricted[top])} of {top}')
    assert not offenders, '\n'.join(offenders)


def ros_free_listed() -> list[str]:
    """The names in the list items of the doc's ROS-free section."""
    return [name for line in section('ROS-free code').splitlines() if line.startswith('- ')
            for name in names(line)]


def ros_free_modules() -> list[str]:
    """The modules the doc calls ROS-free (a package or subpackage stands for all it holds)."""
    listed = ros_free_listed()
    return sorted(m for m in ALL_MODULES
                  if any(m == name or m.startswith(name + '.') for name in listed))


def test_the_ros_free_list_names_modules_of_ours():
    listed = ros_free_listed()
    assert listed and not [name for name in listed if name not in ALL_MODULES]


ROS_FREE = ros_free_modules()


def ros_chain(module: str) -> list[str]:
    """How importing ``module`` reaches ROS, as 'file:line imports X' steps ([] if it does not):
    its own imports and those of every module of ours they load, parent packages included
    (breadth first, each module once)."""
    came = {m: [] for m in loaded(module) if m in ALL_MODULES}
    queue = collections.deque(came)
    while queue:
        current = queue.popleft()
        path = ALL_MODULES[current]
        for line, target in imports(path):
            step = f'{path.relative_to(ROOT)}:{line} imports {target}'
            if ROS_TOP_LEVEL.match(target.split('.')[0]):
                return [*came[current], step]
            ours = module_of(target)
            for inner in loaded(ours) if ours else ():
                if inner in ALL_MODULES and inner not in came:
                    came[inner] = [*came[current], step]
                    queue.append(inner)
    return []


@pytest.mark.parametrize('module', ROS_FREE, ids=ROS_FREE)
def test_ros_free_code_imports_no_ros(module):
    chain = ros_chain(module)
    assert not chain, f'{module} is listed as ROS-free, but:\n' + '\n'.join(chain)


def size_exceptions() -> dict:
    """{module or module.Class: reason} the doc allows over the size limits."""
    found = {}
    for row in table_rows(section('Size limits')):
        (name,), reason = names(row[0]), row[2]
        assert reason, f'{name} is allowed over the size limits without a reason'
        found[name] = reason
    return found


def classes(path: Path) -> dict:
    """{class name: lines} of every class in a file, nested ones too."""
    return {node.name: node.end_lineno - node.lineno + 1
            for node in ast.walk(ast.parse(path.read_text(), str(path)))
            if isinstance(node, ast.ClassDef)}


MODULE_NAMES = sorted(ALL_MODULES)


@pytest.mark.parametrize('module', MODULE_NAMES, ids=MODULE_NAMES)
def test_module_within_size_limits(module):
    lines = len(ALL_MODULES[module].read_text().splitlines())
    assert lines <= MAX_MODULE_LINES or module in size_exceptions(), (
        f'{module} has {lines} lines (limit {MAX_MODULE_LINES}): split it, or list it with a '
        f'reason in docs/architecture.md')


@pytest.mark.parametrize('module', MODULE_NAMES, ids=MODULE_NAMES)
def test_classes_within_size_limits(module):
    allowed = size_exceptions()
    over = {name: lines for name, lines in classes(ALL_MODULES[module]).items()
            if lines > MAX_CLASS_LINES and f'{module}.{name}' not in allowed}
    assert not over, (f'classes over {MAX_CLASS_LINES} lines in {module}: {over}: split them, '
                      f'or list them with a reason in docs/architecture.md')


def test_size_exceptions_are_still_needed():
    """A listed module or class exists and is still over its limit (else the entry goes)."""
    stale = []
    for name in size_exceptions():
        if name in ALL_MODULES:
            over = len(ALL_MODULES[name].read_text().splitlines()) > MAX_MODULE_LINES
        else:
            module, _, cls = name.rpartition('.')
            over = classes(ALL_MODULES[module]).get(cls, 0) > MAX_CLASS_LINES \
                if module in ALL_MODULES else False
        if not over:
            stale.append(name)
    assert not stale, f'listed over the size limits but not (or no longer) over them: {stale}'
