"""The shape of the code the house rules ask for (issue 21): a function reads in one screen."""
import ast
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / 'src'
#: the longest function allowed (lines, decorators excluded, docstring included)
MAX_LINES = 80


def functions():
    for path in sorted(SRC.rglob('*.py')):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                yield path.relative_to(SRC), node


def test_every_function_fits_one_screen():
    long = [f'{path}:{node.lineno} {node.name} ({node.end_lineno - node.lineno + 1} lines)'
            for path, node in functions() if node.end_lineno - node.lineno + 1 >= MAX_LINES]
    assert not long, 'split along its stages: ' + '; '.join(long)


def test_the_check_sees_the_functions():
    names = {node.name for _, node in functions()}
    assert {'ekf_step', 'replay', 'main'} <= names
