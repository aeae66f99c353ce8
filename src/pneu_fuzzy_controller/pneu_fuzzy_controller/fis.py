"""MATLAB Fuzzy Logic Toolbox ``.fis`` files: a small data model, a reader and a writer.

Only what a zero-order Sugeno system needs is supported: ``trimf`` and ``trapmf`` input terms,
``constant`` output terms, AND = min or prod, OR = max, weighted-average defuzzification. Anything
else is rejected with the file, the line and what was found, rather than evaluated differently.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

SUPPORTED_INPUT_MFS = ('trimf', 'trapmf')
SUPPORTED = {
    'Type': ('sugeno',),
    'AndMethod': ('min', 'prod'),
    'OrMethod': ('max',),
    'ImpMethod': ('prod',),
    'AggMethod': ('sum',),
    'DefuzzMethod': ('wtaver',),
}


@dataclass(frozen=True)
class MembershipFunction:
    """One term: ``name``, MATLAB ``kind`` (trimf, trapmf, constant) and its parameters."""

    name: str
    kind: str
    params: tuple[float, ...]

    def trapezoid(self) -> tuple[float, float, float, float]:
        """The term as trapezoid corners (a, b, c, d); a triangle has b == c."""
        if self.kind == 'trimf':
            a, b, c = self.params
            return a, b, b, c
        return tuple(self.params)


@dataclass(frozen=True)
class Variable:
    """An input or output variable with its range and terms."""

    name: str
    range: tuple[float, float]
    terms: tuple[MembershipFunction, ...]

    def term_index(self, name: str) -> int:
        """0-based index of the term called ``name``."""
        for index, term in enumerate(self.terms):
            if term.name == name:
                return index
        raise KeyError(f'variable {self.name!r} has no term {name!r}')


@dataclass(frozen=True)
class Rule:
    """``antecedent[i]``: 1-based term of input i (0 = any); ``consequent``: 1-based output term."""

    antecedent: tuple[int, ...]
    consequent: int
    weight: float = 1.0
    connective: int = 1  # 1 = AND, 2 = OR (MATLAB's encoding)


@dataclass(frozen=True)
class Fis:
    """A zero-order Sugeno fuzzy inference system with one output."""

    name: str
    inputs: tuple[Variable, ...]
    output: Variable
    rules: tuple[Rule, ...]
    and_method: str = 'min'
    or_method: str = 'max'

    def to_text(self) -> str:
        """The system as MATLAB ``.fis`` text (Fuzzy Logic Toolbox file format, version 2.0)."""
        lines = [
            '[System]',
            f"Name='{self.name}'",
            "Type='sugeno'",
            'Version=2.0',
            f'NumInputs={len(self.inputs)}',
            'NumOutputs=1',
            f'NumRules={len(self.rules)}',
            f"AndMethod='{self.and_method}'",
            f"OrMethod='{self.or_method}'",
            "ImpMethod='prod'",
            "AggMethod='sum'",
            "DefuzzMethod='wtaver'",
            '',
        ]
        for index, variable in enumerate(self.inputs, start=1):
            lines += _variable_lines(f'Input{index}', variable)
        lines += _variable_lines('Output1', self.output)
        lines.append('[Rules]')
        for rule in self.rules:
            antecedent = ' '.join(str(term) for term in rule.antecedent)
            lines.append(f'{antecedent}, {rule.consequent} ({_number(rule.weight)}) : '
                         f'{rule.connective}')
        return '\n'.join(lines) + '\n'

    def write(self, path) -> None:
        """Write the system to a ``.fis`` file."""
        Path(path).write_text(self.to_text())

    @classmethod
    def read(cls, path) -> Fis:
        """Read a ``.fis`` file (see module docstring for what is supported)."""
        path = Path(path)
        return cls.from_text(path.read_text(), source=str(path))

    @classmethod
    def from_text(cls, text: str, source: str = '<text>') -> Fis:
        """Parse ``.fis`` text; errors name ``source`` and the line."""
        sections = _sections(text, source)
        system = sections.get('System')
        if system is None:
            raise ValueError(f'{source}: no [System] section')
        for key, allowed in SUPPORTED.items():
            value = _unquote(system.get(key, (0, repr(allowed[0])))[1])
            if value not in allowed:
                line = system.get(key, (0, ''))[0]
                raise ValueError(f'{source}:{line}: {key}={value!r} is not supported '
                                 f'(supported: {list(allowed)})')
        n_inputs = int(system.get('NumInputs', (0, '0'))[1])
        inputs = tuple(_variable(sections, f'Input{i}', source, output=False)
                       for i in range(1, n_inputs + 1))
        output = _variable(sections, 'Output1', source, output=True)
        rules = tuple(_rule(line_no, line, inputs, output, source)
                      for line_no, line in sections.get('Rules', {}).get('__lines__', []))
        if not rules:
            raise ValueError(f'{source}: no rules')
        return cls(name=_unquote(system.get('Name', (0, "'fis'"))[1]), inputs=inputs,
                   output=output, rules=rules,
                   and_method=_unquote(system.get('AndMethod', (0, "'min'"))[1]),
                   or_method=_unquote(system.get('OrMethod', (0, "'max'"))[1]))


def _number(value: float) -> str:
    return f'{value:.12g}'


def _variable_lines(section: str, variable: Variable) -> list[str]:
    lo, hi = variable.range
    lines = [f'[{section}]', f"Name='{variable.name}'", f'Range=[{_number(lo)} {_number(hi)}]',
             f'NumMFs={len(variable.terms)}']
    for index, term in enumerate(variable.terms, start=1):
        params = ' '.join(_number(p) for p in term.params)
        lines.append(f"MF{index}='{term.name}':'{term.kind}',[{params}]")
    return lines + ['']


def _unquote(value: str) -> str:
    return value.strip().strip("'")


def _sections(text: str, source: str) -> dict:
    sections: dict = {}
    current = None
    for line_no, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line or line.startswith(('%', '#')):
            continue
        header = re.fullmatch(r'\[(\w+)\]', line)
        if header:
            current = sections.setdefault(header.group(1), {'__lines__': []})
            continue
        if current is None:
            raise ValueError(f'{source}:{line_no}: {line!r} outside any [section]')
        current['__lines__'].append((line_no, line))
        if '=' in line and not line[0].isdigit():
            key, value = line.split('=', 1)
            current[key.strip()] = (line_no, value.strip())
    return sections


_MF_PATTERN = re.compile(r"'([^']*)'\s*:\s*'([^']*)'\s*,\s*\[([^\]]*)\]")


def _variable(sections, name, source, output):
    section = sections.get(name)
    if section is None:
        raise ValueError(f'{source}: no [{name}] section')
    line_no, range_text = section.get('Range', (0, ''))
    try:
        lo, hi = (float(v) for v in range_text.strip('[]').split())
    except ValueError:
        raise ValueError(f'{source}:{line_no}: [{name}] Range={range_text!r} is not '
                         '[low high]') from None
    if not lo < hi:
        raise ValueError(f'{source}:{line_no}: [{name}] Range low {lo} must be below high {hi}')
    n_terms = int(section.get('NumMFs', (0, '0'))[1])
    terms = []
    for index in range(1, n_terms + 1):
        line_no, text = section.get(f'MF{index}', (0, ''))
        match = _MF_PATTERN.fullmatch(text)
        if not match:
            raise ValueError(f'{source}:{line_no}: [{name}] MF{index} {text!r} is not '
                             "'NAME':'TYPE',[PARAMS]")
        term_name, kind, params_text = match.groups()
        params = tuple(float(v) for v in params_text.split())
        allowed = ('constant',) if output else SUPPORTED_INPUT_MFS
        if kind not in allowed:
            raise ValueError(f'{source}:{line_no}: [{name}] term {term_name!r} has type {kind!r}; '
                             f'supported: {list(allowed)}')
        expected = {'constant': 1, 'trimf': 3, 'trapmf': 4}[kind]
        if len(params) != expected or list(params) != sorted(params):
            raise ValueError(f'{source}:{line_no}: [{name}] term {term_name!r} {kind} needs '
                             f'{expected} non-decreasing parameters, got {list(params)}')
        terms.append(MembershipFunction(term_name, kind, params))
    return Variable(_unquote(section.get('Name', (0, name))[1]), (lo, hi), tuple(terms))


_RULE_PATTERN = re.compile(r'([\d\s-]+),\s*(-?\d+)\s*\(\s*([\d.eE+-]+)\s*\)\s*:\s*([12])')


def _rule(line_no, line, inputs, output, source):
    match = _RULE_PATTERN.fullmatch(line)
    if not match:
        raise ValueError(f'{source}:{line_no}: rule {line!r} is not "IN1 IN2 ..., OUT (W) : C"')
    antecedent = tuple(int(v) for v in match.group(1).split())
    consequent = int(match.group(2))
    if len(antecedent) != len(inputs):
        raise ValueError(f'{source}:{line_no}: rule names {len(antecedent)} inputs, the system '
                         f'has {len(inputs)}')
    for value, variable in zip(antecedent, inputs, strict=True):
        if not 0 <= value <= len(variable.terms):
            raise ValueError(f'{source}:{line_no}: input {variable.name!r} has no term {value} '
                             '(negated terms are not supported)')
    if not 1 <= consequent <= len(output.terms):
        raise ValueError(f'{source}:{line_no}: output {output.name!r} has no term {consequent}')
    return Rule(antecedent, consequent, float(match.group(3)), int(match.group(4)))
