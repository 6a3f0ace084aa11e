"""The README is a guide (at most 250 lines) and every relative link in it and in docs/ leads
to a file of the repository; the moved reference pages are reachable from the README."""
from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / 'README.md', ROOT / 'CHANGELOG.md', *sorted((ROOT / 'docs').glob('*.md'))]
LINK = re.compile(r'\]\(([^)\s]+)\)')


def test_the_readme_is_short():
    assert len((ROOT / 'README.md').read_text().splitlines()) <= 250


@pytest.mark.parametrize('page', PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_relative_links_resolve(page):
    broken = []
    for target in LINK.findall(page.read_text()):
        if target.startswith(('http://', 'https://', 'mailto:', '#')):
            continue
        path = (page.parent / target.split('#')[0]).resolve()
        if not path.exists():
            broken.append(target)
    assert not broken, f'{page.relative_to(ROOT)}: {broken}'


def test_every_docs_page_is_reachable_from_the_readme():
    readme = (ROOT / 'README.md').read_text()
    linked = {(ROOT / t.split('#')[0]).resolve() for t in LINK.findall(readme)}
    seen, todo = set(), [p for p in linked if p.suffix == '.md']
    while todo:                                  # pages linked from pages linked from the README
        p = todo.pop()
        if p in seen or not p.exists():
            continue
        seen.add(p)
        todo += [(p.parent / t.split('#')[0]).resolve() for t in LINK.findall(p.read_text())
                 if t.split('#')[0].endswith('.md') and not t.startswith('http')]
    missing = [str(p.relative_to(ROOT)) for p in (ROOT / 'docs').glob('*.md') if p.resolve() not in seen]
    assert not missing, missing
