"""numpydoc on the public API of the ROS-free packages (issue 16): every public function and
method with parameters has a ``Parameters`` section, and one that returns a value a
``Returns`` section. Read from the source with ast (nothing is imported)."""

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parent.parent / 'src'
PACKAGES = ('pneu_recording', 'pneu_analysis', 'pneu_offline')


def public_functions():
    for package in PACKAGES:
        for path in sorted((SRC / package / package).rglob('*.py')):
            if any(part.startswith('_') and part != '__init__.py' for part in path.parts):
                continue
            tree = ast.parse(path.read_text())
            yield from _functions(tree, f'{package}/{path.relative_to(SRC / package / package)}')


def _functions(tree, where, owner=None):
    for node in tree.body:
        if isinstance(node, ast.ClassDef) and not node.name.startswith('_'):
            yield from _functions(node, where, node.name)
        elif isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) \
                and not node.name.startswith('_') and node.name != 'main':
            yield f'{where}:{owner + "." if owner else ""}{node.name}', node, owner


def _returns_value(function) -> bool:
    if function.returns is not None:
        return not (isinstance(function.returns, ast.Constant) and function.returns.value is None)
    return any(isinstance(n, ast.Return) and n.value is not None for n in ast.walk(function))


def _arguments(function, owner) -> list[str]:
    names = [a.arg for a in (*function.args.posonlyargs, *function.args.args,
                             *function.args.kwonlyargs)]
    if owner and names and names[0] in ('self', 'cls'):
        names = names[1:]
    return names


FUNCTIONS = list(public_functions())


@pytest.mark.parametrize('name, function, owner', FUNCTIONS, ids=[f[0] for f in FUNCTIONS])
def test_public_functions_have_numpydoc_sections(name, function, owner):
    docstring = ast.get_docstring(function) or ''
    if owner and function.name in ('__init__',) or any(
            isinstance(d, ast.Name) and d.id == 'property' for d in function.decorator_list):
        return  # a property's docstring is its one line; a class documents its constructor
    assert docstring, f'{name} has no docstring'
    if _arguments(function, owner):
        assert 'Parameters\n----------' in docstring, f'{name}: no Parameters section'
    if _returns_value(function):
        assert 'Returns\n-------' in docstring or 'Yields\n------' in docstring, \
            f'{name}: no Returns section'
