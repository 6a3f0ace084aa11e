"""The absolute imports of a source file, for the tests that check declared dependencies
(test/pip_install/test_pyproject.py, test/ros/test_package_manifest.py)."""
import ast
from collections.abc import Iterator
from pathlib import Path


def top_level_names(path: Path) -> Iterator[str]:
    """The top-level module of every absolute import in ``path`` (``a`` of ``import a.b`` and of
    ``from a.b import c``; relative imports skipped)."""
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            yield from (a.name.split('.')[0] for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            yield node.module.split('.')[0]
