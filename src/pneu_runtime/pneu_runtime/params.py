"""Node parameters described once, as a table of ``Param``: the node declares them from it,
``--help`` prints it, and the command line and params files are checked against it before any
node starts (unknown names with the closest known one, types, ranges; exit status 2)."""

from __future__ import annotations

import difflib
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import yaml
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.exceptions import InvalidParameterValueException, ParameterException


class StartupError(ValueError):
    """A node cannot start: the message names the parameter, the value and what is allowed, or
    the file."""


@dataclass(frozen=True)
class Param:
    """One ROS parameter of a node: its default, meaning (with unit) and allowed values.

    ``low``/``high`` bound a number (inclusive); ``choices`` lists the allowed strings;
    ``read_only`` parameters are fixed once the node runs.
    """

    name: str
    default: object
    description: str
    low: float | None = None
    high: float | None = None
    choices: tuple[str, ...] | None = None
    read_only: bool = False
    unit: str = ''

    def descriptor(self) -> ParameterDescriptor:
        """The ROS ParameterDescriptor (description with unit, range, read-only)."""
        description = self.description + (f' [{self.unit}]' if self.unit else '')
        if self.choices:
            description += f'; one of {list(self.choices)}'
        descriptor = ParameterDescriptor(description=description, read_only=self.read_only)
        if self.low is not None and type(self.default) is int:
            descriptor.integer_range = [IntegerRange(from_value=int(self.low),
                                                     to_value=int(self.high))]
        elif self.low is not None:
            descriptor.floating_point_range = [FloatingPointRange(from_value=float(self.low),
                                                                  to_value=float(self.high))]
        return descriptor

    def problem(self, value) -> str | None:
        """Why ``value`` is not allowed for this parameter (None if it is)."""
        kind = type(self.default)
        problem = _TYPE_PROBLEMS[kind](self, value) if kind in _TYPE_PROBLEMS else None
        if problem or kind is bool:
            return problem
        if self.low is not None and not self.low <= value <= self.high:
            return (f'{self.name} = {value!r}{self._unit()} is outside the allowed range '
                    f'{self.allowed()}')
        return None

    def _unit(self) -> str:
        return f' {self.unit}' if self.unit and self.unit != '1' else ''

    def allowed(self) -> str:
        """The allowed values in words: a range with its unit, the choices, or the type."""
        if self.low is not None:
            return f'[{self.low:g}, {self.high:g}]{self._unit()}'
        if self.choices:
            return f'one of {list(self.choices)}'
        return type(self.default).__name__

    def help_line(self) -> str:
        flags = ', read-only' if self.read_only else ''
        unit = f' [{self.unit}]' if self.unit else ''
        return (f'  {self.name} (default {_yaml_value(self.default)}; {self.allowed()}{flags})\n'
                f'      {self.description}{unit}')


def _bool_problem(param: Param, value) -> str | None:
    return None if isinstance(value, bool) else f'{param.name} = {value!r} must be true or false'


def _int_problem(param: Param, value) -> str | None:
    if isinstance(value, bool) or not isinstance(value, int):
        return f'{param.name} = {value!r} must be a whole number'
    return None


def _float_problem(param: Param, value) -> str | None:
    if isinstance(value, int) and not isinstance(value, bool):
        return (f'{param.name} = {value!r} must be a floating-point number (ROS types '
                f'parameters: write {value}.0)')
    if not isinstance(value, float):
        return f'{param.name} = {value!r} must be a number'
    if not math.isfinite(value):
        return f'{param.name} = {value!r} is not finite; allowed: {param.allowed()}'
    return None


def _str_problem(param: Param, value) -> str | None:
    if not isinstance(value, str):
        return f'{param.name} = {value!r} must be a string'
    if param.choices and value not in param.choices:
        return f'{param.name} = {value!r} must be one of {list(param.choices)}'
    return None


# A parameter's value checked by the type of its default (rcl types parameters strictly).
_TYPE_PROBLEMS = {bool: _bool_problem, int: _int_problem, float: _float_problem,
                  str: _str_problem}


def _yaml_value(value) -> str:
    if isinstance(value, str):
        return repr(value) if value else "''"
    return yaml.safe_dump(value, default_flow_style=True).strip().removesuffix('...').strip()


def declare(node, params: Sequence[Param]) -> dict:
    """Declare ``params`` on ``node``; return name -> value (overrides applied).

    An override rclpy refuses (``check_startup`` catches them first, but not under a name it
    could not foresee) becomes a StartupError naming the parameter and the allowed values.
    """
    values = {}
    for param in params:
        try:
            values[param.name] = node.declare_parameter(param.name, param.default,
                                                        param.descriptor()).value
        except InvalidParameterValueException as error:
            raise StartupError(f'{param.name}: {_one_line(error.args[0])}; allowed: '
                               f'{param.allowed()}') from None
        except ParameterException as error:
            raise StartupError(f'{param.name}: {_one_line(error.args[0])}') from None
    return values


def check_changes(params: Sequence[Param], parameters) -> list[str]:
    """The problems of a runtime parameter change against the table (type, range, choices,
    read-only); the node's on-set callback adds its cross-parameter rules."""
    table = {p.name: p for p in params}
    problems = []
    for parameter in parameters:
        param = table.get(parameter.name)
        if param is None:
            continue
        if param.read_only:
            problems.append(f'{param.name} is fixed at start (restart the node to change it)')
            continue
        problem = param.problem(parameter.value)
        if problem:
            problems.append(problem)
    return problems


def rejected(problems: list[str]) -> SetParametersResult:
    """The on-set callback's answer for a list of problems (empty: accepted)."""
    if problems:
        return SetParametersResult(successful=False, reason='; '.join(problems))
    return SetParametersResult(successful=True)


# Parameters rclpy declares on every node (not in a node's table, but allowed on its command line).
BUILTIN_PARAMS = (
    Param('use_sim_time', False, 'Use /clock for the node clock (declared by rclpy)'),
    Param('start_type_description_service', True,
          'Offer the type description service (declared by rclpy)', read_only=True),
)


BUILTIN_PREFIXES = ('qos_overrides.',)


class RclLoader(yaml.SafeLoader):
    """YAML as rcl types parameter values: a plain scalar that C's strtod reads whole is a
    double too (``1e-2``, ``nan``, ``inf``; YAML 1.1 alone makes these strings)."""


RclLoader.add_implicit_resolver(
    'tag:yaml.org,2002:float',
    re.compile(r'^[-+]?(?:(?:[0-9]+\.?[0-9]*|\.[0-9]+)[eE][-+]?[0-9]+|nan|inf|infinity)$',
               re.IGNORECASE),
    list('-+.0123456789nNiI'))


def parameter_value(text: str):
    """A ``-p NAME:=VALUE`` value as rcl types it (a string if it is not valid YAML)."""
    if not text:
        return ''
    try:
        return yaml.load(text, Loader=RclLoader)
    except yaml.YAMLError:
        return text


def ros_items(argv: Sequence[str]) -> list[tuple]:
    """The settings of a command line (the parts after ``--ros-args``), in their order:
    ``('-p', node, name, value)`` (``node`` None for a plain ``-p NAME:=VALUE``, else the
    ``NODE:`` of ``-p NODE:NAME:=VALUE``; the value typed as rcl types it), ``('--params-file',
    path)`` and ``('-r', node, '__node' or '__ns', value)`` (other remaps are left out)."""
    found, inside, index = [], False, 0
    items = list(argv)
    while index < len(items):
        item = items[index]
        if item == '--ros-args':
            inside = True
        elif item == '--':
            inside = False
        elif inside and item in ('-p', '--param') and index + 1 < len(items):
            index += 1
            name, separator, text = items[index].partition(':=')
            if not separator:
                raise StartupError(f'-p {items[index]!r}: expected NAME:=VALUE')
            node, _, name = name.rpartition(':')
            found.append(('-p', node or None, name, parameter_value(text)))
        elif inside and item == '--params-file' and index + 1 < len(items):
            index += 1
            found.append(('--params-file', Path(items[index])))
        elif inside and item in ('-r', '--remap') and index + 1 < len(items):
            index += 1
            source, _, target = items[index].partition(':=')
            node, _, what = source.rpartition(':')
            if what in ('__node', '__ns'):
                found.append(('-r', node or None, what, target))
        index += 1
    return found


def section_matches(section: str, node_name: str, namespace: str = '/') -> bool:
    """Whether a params file section names the node ``namespace/node_name``, with rcl's
    wildcards: ``*`` for one name token or part of one, ``**`` for any number of tokens."""
    fully_qualified = '/'.join(('', *namespace.strip('/').split('/'), node_name)).replace('//', '/')
    pattern = ''
    for token in ('/' + section.lstrip('/')).split('/')[1:]:
        if token == '**':
            pattern += '(?:/[^/]+)*'
        else:
            pattern += '/' + re.escape(token).replace(r'\*', '[^/]*')
    return re.fullmatch(pattern, fully_qualified) is not None


def params_file_sections(path: Path) -> list[tuple[str, dict]]:
    """The sections of a ROS 2 params file, in its order: (section name, {parameter: value}),
    nested namespaces flattened as rcl names them; StartupError naming the file if it cannot
    be used."""
    if not path.is_file():
        raise StartupError(f'--params-file {path}: no such file')
    try:
        document = yaml.load(path.read_text(), Loader=RclLoader)
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as error:
        raise StartupError(f'--params-file {path}: not a readable YAML file '
                           f'({_one_line(error)})') from None
    if not isinstance(document, dict):
        raise StartupError(f'--params-file {path}: expected node sections with ros__parameters')
    sections = []
    for section, content in document.items():
        if not isinstance(content, dict) or not isinstance(content.get('ros__parameters'), dict):
            raise StartupError(f'--params-file {path}: section {str(section)!r} has no '
                               'ros__parameters mapping')
        sections.append((str(section), _flatten(content['ros__parameters'])))
    return sections


def _flatten(mapping: dict, prefix: str = '') -> dict:
    """Nested parameter namespaces as rcl names them (``a: {b: 1}`` -> ``a.b``)."""
    flat = {}
    for key, value in mapping.items():
        if isinstance(value, dict):
            flat.update(_flatten(value, f'{prefix}{key}.'))
        else:
            flat[f'{prefix}{key}'] = value
    return flat


def check_startup(params: Sequence[Param], node_name: str, argv: Sequence[str]) -> None:
    """Reject, before any node starts, unknown names (with the closest known one), values of
    the wrong type or outside their range, and params files that do not exist or do not
    parse."""
    check_startup_nodes({node_name: params}, argv)


def check_startup_nodes(nodes: Mapping[str, Sequence[Param]], argv: Sequence[str]) -> None:
    """``check_startup`` for a process of several nodes (``nodes``: {node name: its
    parameters}), with rcl's model of the settings: one list of sections (a params file's, in
    its order; ``/**`` for a plain ``-p``, ``NODE`` for ``-p NODE:NAME:=VALUE``), in the order
    the command line first names them, a name given again replacing its value in place; each
    node applies the sections that match it in that order. A setting must be a parameter of
    at least one node it gives its value to, and each of those that has it checks the value.
    ``-r __node:=`` renames every node of the process (refused when there are several),
    ``-r NODE:__node:=`` that one; ``__ns`` likewise."""
    items = ros_items(argv)
    names, namespaces = _renamed(nodes, items)
    sections = _sections(items)
    reached = {}  # (where, name, repr(value)) -> (value, the nodes it gives that value)
    for node in nodes:
        final = {}
        for section, values in sections.items():
            if section_matches(section, names[node], namespaces[node]):
                final.update(values)
        for name, (value, where) in final.items():
            reached.setdefault((where, name, repr(value)), (value, []))[1].append(node)
    tables = {name: {p.name: p for p in (*BUILTIN_PARAMS, *params)}
              for name, params in nodes.items()}
    for (where, name, _), (value, given) in reached.items():
        if not name.startswith(BUILTIN_PREFIXES):
            _check_setting(where, name, value, {names[node]: tables[node] for node in given})


def _renamed(nodes, items) -> tuple[dict, dict]:
    """({node: its name}, {node: its namespace}) after the ``-r`` items of ``ros_items``."""
    names, namespaces = {name: name for name in nodes}, dict.fromkeys(nodes, '/')
    for item in (item for item in items if item[0] == '-r'):
        _, target, what, value = item
        if target is None and what == '__node' and len(nodes) > 1:
            raise StartupError(f'-r __node:={value}: would rename all of this process\'s '
                               f'nodes ({", ".join(nodes)}) to one name')
        for node in nodes:
            if target in (None, node):
                (names if what == '__node' else namespaces)[node] = value
    return names, namespaces


def _sections(items) -> dict:
    """rcl's sections of the ``ros_items``: {section: {name: (value, where)}}, in the order
    the command line first names each (a name given again replaces its value in place)."""
    sections = {}
    for item in items:
        if item[0] == '--params-file':
            for section, values in params_file_sections(item[1]):
                sections.setdefault(section, {}).update(
                    (name, (value, f'{item[1]}: ')) for name, value in values.items())
        elif item[0] == '-p':
            _, target, name, value = item
            sections.setdefault(target or '/**', {})[name] = (value, '-p ')
    return sections


def _check_setting(where: str, name: str, value, tables: dict) -> None:
    """One setting against the tables of the nodes it reaches ({node name: {name: Param}})."""
    owners = [table[name] for table in tables.values() if name in table]
    if not owners:
        known = sorted({known for table in tables.values() for known in table})
        close = difflib.get_close_matches(name, known, n=1)
        hint = f'; did you mean {close[0]!r}?' if close else ''
        raise StartupError(f'{where}{name!r} is not a parameter of {" or ".join(tables)}'
                           f'{hint} (see --help)')
    for param in owners:
        problem = param.problem(value)
        if problem:
            raise StartupError(where + problem)


def _one_line(error: Exception) -> str:
    return ' '.join(str(error).split())

