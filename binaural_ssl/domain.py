"""
Domain sentence files (docs/interfaces.md): UTF-8 text, one sentence per line.

Blank lines and lines starting with ``#`` are ignored. Sentences are normalised (Unicode NFKC,
case-folded, punctuation other than apostrophes removed, single spaces), so that the
recognizer's output and the domain compare as words. Letters keep their accents ("café" stays
"café" and never merges with "caf"); the recognizers are English, so a line with letters they
cannot pronounce (outside the Latin script once accents are removed) is refused in one line
that names it.
"""

from pathlib import Path
import re
import unicodedata

from binaural_ssl.config_files import config_file
from binaural_ssl.errors import DataFormatError

_PRONOUNCEABLE_RE = re.compile(r"[a-z0-9' ]*")
_APOSTROPHES = str.maketrans({'\u2019': "'", '\u02bc': "'", '\u2018': "'"})


def default_domain_path() -> Path:
    """Return the default domain (the expansion of ``config/domain.jsgf``)."""
    return config_file('domain_sentences.txt')


def normalize_sentence(text: str) -> str:
    """NFKC, case-fold, keep letters and digits of any script and apostrophes, one space."""
    text = unicodedata.normalize('NFKC', text).casefold().translate(_APOSTROPHES)
    kept = ''.join(ch if ch == "'" or unicodedata.category(ch)[0] in 'LNM' else ' '
                   for ch in text)
    return ' '.join(unicodedata.normalize('NFC', kept).split())


def fold_accents(text: str) -> str:
    """Return ``text`` without combining marks ("café" -> "cafe"), for pronunciation."""
    return ''.join(ch for ch in unicodedata.normalize('NFKD', text)
                   if not unicodedata.combining(ch))


def pronounceable(sentence: str) -> bool:
    """Return True when a normalised sentence is Latin letters, digits and apostrophes."""
    return _PRONOUNCEABLE_RE.fullmatch(fold_accents(sentence)) is not None


def parse_domain(text: str, *, source: str = 'domain') -> list[str]:
    """Parse domain text into normalised, de-duplicated sentences (order kept)."""
    if text.lstrip('\ufeff \t\r\n').startswith('#JSGF'):
        raise DataFormatError(f'{source}: a JSGF grammar, not a list of sentences: give the '
                              'sentences it accepts, one per line (config/domain_sentences.txt '
                              'is config/domain.jsgf expanded)')
    sentences: list[str] = []
    seen: set[str] = set()
    for number, line in enumerate(text.splitlines(), start=1):
        line = line.strip()
        if not line or line.startswith('#'):
            continue
        sentence = normalize_sentence(line)
        if sentence and not pronounceable(sentence):
            raise DataFormatError(
                f'{source}: line {number}: {line[:60]!r} has letters the recognizers cannot '
                'pronounce (they are English: Latin letters, accents allowed)')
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
