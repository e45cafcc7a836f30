"""
Domain sentence files (docs/interfaces.md): UTF-8 text, one sentence per line.

Blank lines and lines starting with ``#`` are ignored. Sentences are normalised to lower case
with single spaces, so that the recognizer's output and the domain compare as words.
"""

from pathlib import Path
import re

from binaural_ssl.config_files import config_file
from binaural_ssl.errors import DataFormatError

_WORD_RE = re.compile(r"[^a-z0-9' ]+")


def default_domain_path() -> Path:
    """Return the default domain (the expansion of ``config/domain.jsgf``)."""
    return config_file('domain_sentences.txt')


def normalize_sentence(text: str) -> str:
    """Lower-case, strip punctuation other than apostrophes, and collapse whitespace."""
    return ' '.join(_WORD_RE.sub(' ', text.lower()).split())


def parse_domain(text: str, *, source: str = 'domain') -> list[str]:
    """Parse domain text into normalised, de-duplicated sentences (order kept)."""
    if text.lstrip('\ufeff \t\r\n').startswith('#JSGF'):
        raise DataFormatError(f'{source}: a JSGF grammar, not a list of sentences: give the '
                              'sentences it accepts, one per line (config/domain_sentences.txt '
                              'is config/domain.jsgf expanded)')
    sentences: list[str] = []
    seen: set[str] = set()
    for line in text.splitlines():
        line = line.strip()
        if not line or line.startswith('#'):
            continue
        sentence = normalize_sentence(line)
        if sentence and sentence not in seen:
            seen.add(sentence)
            sentences.append(sentence)
    if not sentences:
        raise DataFormatError(f'{source}: no sentences (only blank lines or # comments)')
    return sentences


def load_domain(path: str | Path | None = None) -> list[str]:
    """Read a domain file; ``None`` gives the package's default domain."""
    path = Path(path) if path is not None else default_domain_path()
    if not path.is_file():
        raise DataFormatError(f'{path}: no such domain file')
    try:
        text = path.read_bytes().decode('utf-8')
    except UnicodeDecodeError as exc:
        raise DataFormatError(
            f'{path}: domain file is not UTF-8 text (byte {exc.start})') from None
    return parse_domain(text, source=str(path))
