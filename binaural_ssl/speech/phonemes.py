"""
Grapheme-to-phoneme conversion for DOCKS (paper Sec. III-C, "grapheme to phoneme [53]").

Words are looked up in the CMU pronouncing dictionary that pocketsphinx ships
(``pocketsphinx.get_model_path('en-us/cmudict-en-us.dict')``); a word that is not in it gets
phonemes from a small rule-based letter-to-sound fallback, so that no word is ever dropped.
Phonemes are ARPAbet symbols without stress marks (39 phones); each phone maps to one
character so that rapidfuzz can compute phoneme-level Levenshtein distances on strings.
"""

from pathlib import Path
import re
import threading

from binaural_ssl.domain import fold_accents
from binaural_ssl.errors import ModelError
from binaural_ssl.model_files import pocketsphinx_model_dir

# The 39 ARPAbet phones of the CMU dictionary, each mapped to one character (PHONE_CHARS).
PHONES = ('AA', 'AE', 'AH', 'AO', 'AW', 'AY', 'B', 'CH', 'D', 'DH', 'EH', 'ER', 'EY', 'F', 'G',
          'HH', 'IH', 'IY', 'JH', 'K', 'L', 'M', 'N', 'NG', 'OW', 'OY', 'P', 'R', 'S', 'SH', 'T',
          'TH', 'UH', 'UW', 'V', 'W', 'Y', 'Z', 'ZH')
PHONE_CHARS = 'abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLM'
PHONE_TO_CHAR = dict(zip(PHONES, PHONE_CHARS))
_PHONE_SET = frozenset(PHONE_TO_CHAR)
# Stress marks of the CMU dictionary (AH0, EY1) are digits; the phones are compared without.
_STRIP_DIGITS = str.maketrans('', '', '0123456789')

_DIGITS = ('zero', 'one', 'two', 'three', 'four', 'five', 'six', 'seven', 'eight', 'nine')
_VOWELS = set('aeiouy')

# Letter-to-sound rules: longest grapheme first; each maps to a tuple of phones. Context rules
# (soft c/g, magic e, final y) are applied in ``letter_to_sound``.
_LTS_RULES = {
    'tion': ('SH', 'AH', 'N'), 'sion': ('ZH', 'AH', 'N'), 'ough': ('AO',), 'augh': ('AO',),
    'igh': ('AY',), 'tch': ('CH',), 'dge': ('JH',), 'sch': ('S', 'K'), 'que': ('K',),
    'ch': ('CH',), 'sh': ('SH',), 'th': ('TH',), 'ph': ('F',), 'wh': ('W',), 'ck': ('K',),
    'ng': ('NG',), 'qu': ('K', 'W'), 'kn': ('N',), 'wr': ('R',), 'gh': ('G',),
    'ee': ('IY',), 'ea': ('IY',), 'oo': ('UW',), 'ou': ('AW',), 'ow': ('OW',), 'oi': ('OY',),
    'oy': ('OY',), 'ai': ('EY',), 'ay': ('EY',), 'ey': ('EY',), 'ei': ('EY',), 'au': ('AO',),
    'aw': ('AO',), 'ie': ('IY',), 'oa': ('OW',), 'ue': ('UW',), 'ew': ('UW',), 'ar': ('AA', 'R'),
    'er': ('ER',), 'ir': ('ER',), 'ur': ('ER',), 'or': ('AO', 'R'),
    'a': ('AE',), 'b': ('B',), 'c': ('K',), 'd': ('D',), 'e': ('EH',), 'f': ('F',),
    'g': ('G',), 'h': ('HH',), 'i': ('IH',), 'j': ('JH',), 'k': ('K',), 'l': ('L',),
    'm': ('M',), 'n': ('N',), 'o': ('AA',), 'p': ('P',), 'q': ('K',), 'r': ('R',), 's': ('S',),
    't': ('T',), 'u': ('AH',), 'v': ('V',), 'w': ('W',), 'x': ('K', 'S'), 'y': ('Y',),
    'z': ('Z',),
}
_LONG_VOWEL = {'a': ('EY',), 'e': ('IY',), 'i': ('AY',), 'o': ('OW',), 'u': ('UW',),
               'y': ('AY',)}
_MAX_RULE = max(len(k) for k in _LTS_RULES)


def encode_phones(phones) -> str:
    """Return ARPAbet phones as one character per phone; others (SIL, fillers) are skipped."""
    return ''.join(PHONE_TO_CHAR[p] for p in phones if p in PHONE_TO_CHAR)


def letter_to_sound(word: str) -> tuple[str, ...]:
    """
    Return ARPAbet phones for any word by rules (the fallback for out-of-dictionary words).

    Digits are spelled digit by digit; characters other than a-z, 0-9 and apostrophes are
    ignored. A word with no letter or digit gives an empty tuple.
    """
    word = word.lower()
    if any(ch.isdigit() for ch in word):
        phones: list[str] = []
        for part in re.findall(r'[0-9]|[a-z]+', word):
            phones.extend(letter_to_sound(_DIGITS[int(part)]) if part.isdigit()
                          else letter_to_sound(part))
        return tuple(phones)
    letters = re.sub(r'[^a-z]', '', word)
    # Silent final e after a consonant (make, the e of 'code'); keep it in short words (be, he).
    magic_e = (len(letters) > 2 and letters.endswith('e') and letters[-2] not in _VOWELS
               and letters[-3] in _VOWELS)
    if magic_e:
        letters = letters[:-1]
    phones = []
    i = 0
    while i < len(letters):
        nxt = letters[i + 1] if i + 1 < len(letters) else ''
        ch = letters[i]
        if ch in 'cg' and nxt in ('e', 'i', 'y'):
            phones.append('S' if ch == 'c' else 'JH')
            i += 1
            continue
        if ch == 'y' and i == len(letters) - 1 and i > 0:
            phones.append('AY' if len(letters) <= 3 else 'IY')
            i += 1
            continue
        if magic_e and ch in _LONG_VOWEL and i == len(letters) - 2:
            phones.extend(_LONG_VOWEL[ch])
            i += 1
            continue
        for size in range(min(_MAX_RULE, len(letters) - i), 0, -1):
            rule = _LTS_RULES.get(letters[i:i + size])
            if rule is not None:
                phones.extend(rule)
                i += size
                break
        else:  # pragma: no cover - every single letter a-z has a rule
            i += 1
    # Merge doubled consonants (ll, ss, tt) into one phone, as English spells them.
    merged = [p for k, p in enumerate(phones) if k == 0 or p != phones[k - 1] or
              p in ('AH', 'IH', 'EH', 'AE', 'AA')]
    return tuple(merged)


def default_dictionary_path() -> Path:
    """Return the CMU dictionary shipped with pocketsphinx."""
    return pocketsphinx_model_dir() / 'en-us' / 'cmudict-en-us.dict'


class PhonemeDictionary:
    """
    Word -> ARPAbet phones, from a CMU-format dictionary with a letter-to-sound fallback.

    Parameters
    ----------
    path
        A CMU-format dictionary (``word PH PH ...``, alternates ``word(2) ...``); ``None`` is
        the one pocketsphinx ships. Only the first pronunciation of a word is used.

    """

    def __init__(self, path: str | Path | None = None) -> None:
        self.path = Path(path) if path is not None else default_dictionary_path()
        if not self.path.is_file():
            raise ModelError(f'{self.path}: pronunciation dictionary not found')
        self._words: dict[str, tuple[str, ...]] = {}
        self._alternates: dict[str, list[tuple[str, ...]]] = {}
        # One translate and one set test per line, not a regex per phone: the dictionary has
        # ~135k lines and every recognizer start reads it.
        with open(self.path, encoding='utf-8', errors='replace') as handle:
            for line in handle:
                parts = line.split(None, 1)
                if len(parts) < 2:
                    continue
                phones = tuple(parts[1].translate(_STRIP_DIGITS).upper().split())
                if not phones or not _PHONE_SET.issuperset(phones):
                    continue
                word = parts[0].lower()
                if '(' in word:
                    self._alternates.setdefault(word.split('(')[0], []).append(phones)
                else:
                    self._words.setdefault(word, phones)
        if not self._words:
            raise ModelError(f'{self.path}: no pronunciations found')
        self.fallback_words: set[str] = set()

    def __contains__(self, word: str) -> bool:
        """Return True when ``word`` is in the dictionary (not the fallback)."""
        return word.lower() in self._words

    def word_phones(self, word: str) -> tuple[str, ...]:
        """Return the phones of one word (dictionary, else letter-to-sound; accents folded)."""
        key = fold_accents(word.lower())
        phones = self._words.get(key)
        if phones is None and "'" in key:
            phones = self._words.get(key.replace("'", ''))
        if phones is None:
            phones = letter_to_sound(key)
            self.fallback_words.add(key)
        return phones

    def pronunciations(self, word: str) -> list[tuple[str, ...]]:
        """Return every pronunciation of a word (dictionary entry and alternates, or LTS)."""
        key = fold_accents(word.lower())
        first = self.word_phones(key)
        return [first] + [p for p in self._alternates.get(key, []) if p != first]

    def sentence_phones(self, sentence: str) -> tuple[str, ...]:
        """Return the phones of a whitespace-separated sentence, words concatenated."""
        phones: list[str] = []
        for word in sentence.split():
            phones.extend(self.word_phones(word))
        return tuple(phones)

    def encode(self, sentence: str) -> str:
        """Return a sentence as a string with one character per phone (for rapidfuzz)."""
        return encode_phones(self.sentence_phones(sentence))


_DEFAULT: PhonemeDictionary | None = None
_LOCK = threading.Lock()


def default_dictionary() -> PhonemeDictionary:
    """Return the shared dictionary of pocketsphinx's CMU dict (loaded once, ~0.3 s)."""
    global _DEFAULT
    with _LOCK:
        if _DEFAULT is None:
            _DEFAULT = PhonemeDictionary()
        return _DEFAULT
