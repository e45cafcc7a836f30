"""
docs/results.md stays a reference; citations of its sections point to sections that exist.

The page gives the current figure of each measurement with the command that reproduces it;
dates, commit hashes and before/after narratives belong in docs/history.md. Pure: reads text
files only.
"""

from pathlib import Path
import re

import pytest

ROOT = Path(__file__).resolve().parents[2]
RESULTS = ROOT / 'docs' / 'results.md'

DATE = re.compile(r'\b(19|20)\d\d-[01]\d-[0-3]\d\b')
# A commit: 7-40 hex digits in a code span, after the word "commit", or a bare token that
# mixes digits and the letters a-f (a word or a plain number is neither).
HASH_SPAN = re.compile(r'`[0-9a-f]{7,40}\^?`')
HASH_AFTER_COMMIT = re.compile(r'\bcommits?\W{1,3}[0-9a-f]{7,40}\b', re.IGNORECASE)
HASH_BARE = re.compile(r'(?<![\w.-])(?=[0-9a-f]*\d)(?=[0-9a-f]*[a-f])[0-9a-f]{7,40}(?![\w-])')
HISTORY_PHRASES = ('before/after', 'last stop', "the issue's targets", 'previous session',
                   'earlier session', 'this stop')
# A figure: a number with a unit, a percentage or a table row of numbers.
FIGURE = re.compile(r'\d(\.\d+)? ?(%|deg\b|ms\b|s\b|dB\b|MB\b)|^\|.*\d.*\|$', re.MULTILINE)
# A command: a code span that runs something.
COMMAND = re.compile(r'`(binaural-ssl|python -m|pytest|bash) [^`]*`')
HEADING = re.compile(r'^(#{2,4}) +(.+)$', re.MULTILINE)


def sections(text: str) -> list[tuple[str, str]]:
    """Return ``(heading, body)`` of every ``##``-``####`` section (body up to the next one)."""
    marks = list(HEADING.finditer(text))
    ends = [m.start() for m in marks[1:]] + [len(text)]
    return [(m.group(2).strip(), text[m.end():end]) for m, end in zip(marks, ends)]


def problems(text: str) -> list[str]:
    """Return what keeps ``text`` from being a reference page (empty when it is one)."""
    found = [f'date {m.group(0)}' for m in DATE.finditer(text)]
    for pattern in (HASH_SPAN, HASH_AFTER_COMMIT, HASH_BARE):
        found += [f'commit {m.group(0)!r}' for m in pattern.finditer(text)]
    lowered = text.lower()
    found += [f'phrase {p!r}' for p in HISTORY_PHRASES if p in lowered]
    found += [f'section {h!r} has figures but no command' for h, body in sections(text)
              if FIGURE.search(body) and not COMMAND.search(body)]
    return found


def heading_names(text: str) -> list[str]:
    """Return the page's headings without markdown code marks, lower case."""
    return [h.replace('`', '').lower() for h, _ in sections(text)]


# docs/results.md cited with a section name: 'docs/results.md, "Table I"' in code and YAML,
# '[results.md](results.md), "Table I"' or '([results](results.md), "Table I")' in markdown.
CITATION = re.compile(r'(?:\[results(?:\.md)?\]\(results\.md\)|results\.md)\)?,\s*'
                      r'["\'\u201c]([^"\'\u201d]+)["\'\u201d]')


def citations(text: str) -> list[str]:
    """Return the section names cited after a reference to results.md in ``text``."""
    joined = ' '.join(line.strip().lstrip('#').strip() for line in text.splitlines())
    return [m.group(1) for m in CITATION.finditer(joined)]


def citing_files() -> list[Path]:
    """Return the files that may cite docs/results.md (this test excluded)."""
    files = [ROOT / 'README.md', *sorted((ROOT / 'docs').glob('*.md'))]
    for folder, pattern in (('binaural_ssl', '*.py'), ('launch_scripts', '*.py'),
                            ('config', '*.yaml'), ('test', '*.py')):
        files += sorted((ROOT / folder).rglob(pattern))
    return [f for f in files if f.name != Path(__file__).name and f != RESULTS]


def test_results_page_is_a_reference():
    assert problems(RESULTS.read_text(encoding='utf-8')) == []


def test_results_page_is_a_few_hundred_lines():
    assert len(RESULTS.read_text(encoding='utf-8').splitlines()) <= 540


@pytest.mark.parametrize('text, kind', [
    ('## Start-up (2026-12-19)\n\n`binaural-ssl demo`: 5 s\n', 'date'),
    ('## A\n\nmeasured at `29259f2` with `binaural-ssl demo`: 5 s\n', 'commit'),
    ('## A\n\nthe tree before commit af4b712 (`binaural-ssl demo`): 5 s\n', 'commit'),
    ('## A\n\nmain at dbe3619, `binaural-ssl demo`: 5 s\n', 'commit'),
    ('## A\n\n0.019 idle last stop (`binaural-ssl demo`)\n', 'phrase'),
    ('## A\n\nthe before/after table of `binaural-ssl demo`\n', 'phrase'),
    ('## A\n\nbin accuracy 96.9 %, no command\n', 'section'),
    ('## A\n\n| x | 1.0 |\n|---|---|\n', 'section'),
])
def test_the_checks_catch_history(text, kind):
    assert any(p.startswith(kind) for p in problems(text)), problems(text)


@pytest.mark.parametrize('text', [
    '## A\n\n`binaural-ssl benchmark ssl --full`: 96.9 % [95.1-99.6], seed 2018\n',
    '## A\n\nweight decay 1e-3, 43744 windows, `python -m binaural_ssl.control.loop`: 3.0\n',
    '## How fast\n\n### B\n\n`pytest -q test/test_colcon_install.py`: 3 passed in 7.5 s\n',
])
def test_the_checks_pass_a_reference(text):
    assert problems(text) == []


def test_cited_sections_of_the_results_page_exist():
    names = heading_names(RESULTS.read_text(encoding='utf-8'))
    missing = [f'{path.relative_to(ROOT)}: {name!r}'
               for path in citing_files()
               for name in citations(path.read_text(encoding='utf-8'))
               if not any(h.startswith(name.replace('`', '').lower()) for h in names)]
    assert missing == []


def test_citations_are_found():
    assert citations('# (docs/results.md, "Optimal\n    # listening angle").') == [
        'Optimal listening angle']
    assert citations('[results.md](results.md), "Calibrated rejection thresholds")') == [
        'Calibrated rejection thresholds']
    assert citations("(docs/results.md, 'Real-time\n        factors')") == ['Real-time factors']
