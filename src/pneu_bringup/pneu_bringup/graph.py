"""The rig's node graph as the launch file defines it, read without ros2 launch.

launch/rig.launch.xml is the one definition of the graph: its arguments and their defaults, its
nodes, their parameters and the condition on each. ros2 launch runs it in the container; on the
host (ros2 launch is not on PyPI) tools/launch_graph.py starts the commands this module reads
from it, and the tests check docker/compose.yaml against it. Only the substitutions the file
uses are understood: ``$(var NAME)``, ``$(find-pkg-share PKG)`` and ``$(eval '...')`` of string
comparisons; anything else is an error, not a guess.
"""

from __future__ import annotations

import ast
import dataclasses
import operator
import re
import xml.etree.ElementTree as ElementTree
from collections.abc import Callable
from pathlib import Path

LAUNCH_FILE = 'rig.launch.xml'
VAR = re.compile(r'\$\(var (\w+)\)')
FIND_PKG_SHARE = re.compile(r'\$\(find-pkg-share (\w+)\)')
EVAL = re.compile(r"\$\(eval '((?:\\.|[^'\\])*)'\)")
_COMPARISONS = {ast.Eq: operator.eq, ast.NotEq: operator.ne}
_TRUE, _FALSE = ('true', '1'), ('false', '0')  # launch's spellings of a condition's value


@dataclasses.dataclass(frozen=True)
class Arg:
    """A launch argument: its ``name``, ``default`` (text, unresolved), ``description`` and
    ``choices`` (its ``<choice value>`` children: the values launch accepts; empty: any)."""

    name: str
    default: str
    description: str
    choices: tuple = ()


@dataclasses.dataclass(frozen=True)
class Node:
    """A ``<node>`` of the launch file, its texts unresolved.

    ``params`` maps a parameter's name to its value; ``params_files`` are the ``<param from>``
    files; ``condition`` is the ``if`` attribute (None: always); ``on_exit`` is e.g.
    ``'shutdown'`` for the node whose exit ends the launch; ``name`` is None for a process that
    names its nodes itself.
    """

    package: str
    executable: str
    name: str
    params: dict
    params_files: tuple
    condition: str | None
    on_exit: str | None


@dataclasses.dataclass(frozen=True)
class Graph:
    """The launch file: its ``args`` ({name: Arg}, in file order) and its ``nodes``."""

    args: dict
    nodes: tuple

    def node(self, executable: str) -> Node:
        """The node that runs ``executable``."""
        return next(node for node in self.nodes if node.executable == executable)


def launch_path() -> Path:
    """The installed launch file, where ``ros2 launch pneu_bringup rig.launch.xml`` finds it.

    Returns
    -------
    Path
        ``<share of pneu_bringup>/launch/rig.launch.xml``.
    """
    from ament_index_python.packages import get_package_share_directory

    return Path(get_package_share_directory('pneu_bringup')) / 'launch' / LAUNCH_FILE


def find_installed_share(package: str) -> str:
    """``$(find-pkg-share PACKAGE)`` as ros2 launch resolves it (the ament index)."""
    from ament_index_python.packages import get_package_share_directory

    return get_package_share_directory(package)


def read(path: Path) -> Graph:
    """Read a launch file.

    Parameters
    ----------
    path : Path
        The launch XML file.

    Returns
    -------
    Graph
        Its arguments and nodes, every text as written (substitutions unresolved).
    """
    root = ElementTree.parse(path).getroot()
    args = {arg.get('name'): Arg(arg.get('name'), arg.get('default'), arg.get('description'),
                                 tuple(choice.get('value') for choice in arg.iter('choice')))
            for arg in root.iter('arg')}
    nodes = tuple(Node(
        package=node.get('pkg'), executable=node.get('exec'), name=node.get('name'),
        params={p.get('name'): p.get('value') for p in node.iter('param') if p.get('name')},
        params_files=tuple(p.get('from') for p in node.iter('param') if p.get('from')),
        condition=node.get('if'), on_exit=node.get('on_exit')) for node in root.iter('node'))
    return Graph(args, nodes)


def argument_values(graph: Graph, given: dict) -> dict:
    """The value of every launch argument: ``given`` over the defaults.

    Parameters
    ----------
    graph : Graph
        The launch file.
    given : dict
        {argument name: value text}, as ``name:=value`` on a ros2 launch command line.

    Returns
    -------
    dict
        {argument name: value text} for every argument of the file.

    Raises
    ------
    ValueError
        For a name the launch file does not declare (the message lists those it does), or a
        value that is not one of the argument's choices (as ros2 launch refuses it).
    """
    unknown = sorted(set(given) - set(graph.args))
    if unknown:
        raise ValueError(f'launch argument {unknown[0]!r} is not one of {LAUNCH_FILE}: '
                         f'{", ".join(graph.args)}')
    for name, value in given.items():
        choices = graph.args[name].choices
        if choices and value not in choices:
            raise ValueError(f'launch argument {name} = {value!r} is not one of '
                             f'{", ".join(choices)}')
    return {name: given.get(name, arg.default) for name, arg in graph.args.items()}


def resolve(text: str, values: dict, find_share: Callable[[str], str]) -> str:
    """Substitute ``$(var)``, ``$(find-pkg-share)`` and ``$(eval)`` in ``text``.

    Parameters
    ----------
    text : str
        A value or attribute of the launch file.
    values : dict
        {argument name: value text} (argument_values).
    find_share : callable
        ``find_share(package)`` is the package's share folder.

    Returns
    -------
    str
        The text as ros2 launch would pass it on.
    """
    for _ in range(5):  # a value may hold substitutions itself (a default naming a share)
        text = VAR.sub(lambda match: values[match.group(1)], text)
    text = FIND_PKG_SHARE.sub(lambda match: find_share(match.group(1)), text)
    text = EVAL.sub(lambda match: str(_evaluate(match.group(1).replace("\\'", "'"))), text)
    if '$(' in text:
        raise ValueError(f'{LAUNCH_FILE}: a substitution this reader does not know in {text!r}')
    return text


def _evaluate(expression: str) -> bool:
    """``$(eval)`` of comparisons of string literals (``'a' == 'b'``, ``!=``, and, or, not):
    all the launch file asks, evaluated without eval()."""
    def value(node):
        if isinstance(node, ast.Constant) and isinstance(node.value, str):
            return node.value
        if isinstance(node, ast.Compare) and len(node.ops) == 1 and \
                type(node.ops[0]) in _COMPARISONS:
            return _COMPARISONS[type(node.ops[0])](value(node.left), value(node.comparators[0]))
        if isinstance(node, ast.BoolOp):
            results = [value(operand) for operand in node.values]
            return all(results) if isinstance(node.op, ast.And) else any(results)
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.Not):
            return not value(node.operand)
        raise ValueError(f'{LAUNCH_FILE}: $(eval) of {expression!r} is not a string comparison')

    return value(ast.parse(expression, mode='eval').body)


def runs(node: Node, values: dict, find_share: Callable[[str], str]) -> bool:
    """Whether ``node`` is started: its ``if`` condition, resolved (True without one)."""
    if node.condition is None:
        return True
    condition = resolve(node.condition, values, find_share).strip().lower()
    if condition not in _TRUE + _FALSE:
        raise ValueError(f'{LAUNCH_FILE}: the condition of node {node.name!r} is '
                         f'{condition!r}, not true or false')
    return condition in _TRUE


def ros_args(node: Node, values: dict, find_share: Callable[[str], str]) -> list:
    """The node's ``--ros-args`` as ros2 launch gives them: its name (if it has one), its
    parameters files, then its parameters (a later setting wins, as in the file).

    Parameters
    ----------
    node : Node
        A node of the launch file.
    values : dict
        {argument name: value text} (argument_values).
    find_share : callable
        ``find_share(package)`` is the package's share folder.

    Returns
    -------
    list of str
        The arguments after ``--ros-args``.
    """
    # A node without a name names its nodes itself (emulated_rig: a remap would rename both).
    args = ['-r', f'__node:={node.name}'] if node.name else []
    for params_file in node.params_files:
        args += ['--params-file', resolve(params_file, values, find_share)]
    for name, value in node.params.items():
        args += ['-p', f'{name}:={resolve(value, values, find_share)}']
    return args
