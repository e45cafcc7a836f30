"""
DOCKS domain-dependent phonetic post-processing (paper Sec. III-C).

Every hypothesis of the recognizer's N-best list and every domain sentence are turned into
phoneme sequences; the phoneme-level Levenshtein distance between each hypothesis and each
sentence is computed (rapidfuzz, one character per phone); the domain sentence with the
smallest distance to any hypothesis wins.

An extension (``match(..., phones=...)``): a phone recognizer's output (pocketsphinx's phone
loop, as domain-independent as the N-best) is a second witness. The winner then minimises
``d_nbest / n + d_phones / n`` (``n`` the sentence's phoneme count): the normalised distance
of its closest N-best hypothesis plus that of the phone string. When the general language
model's words are wrong (an unfamiliar voice), the phones often still carry the sentence.

Unlike the paper, out-of-domain speech is rejected:
the winning distance divided by the winner's phoneme count (the normalised distance) must not
exceed ``reject_threshold`` (calibrated by ``binaural-ssl benchmark asr``: docs/results.md,
'Calibrated rejection thresholds').
"""

from collections.abc import Sequence
from dataclasses import dataclass

from binaural_ssl.domain import normalize_sentence
from binaural_ssl.errors import DataFormatError
from binaural_ssl.ranges import check_ranges, Range
from binaural_ssl.speech.calibration import CALIBRATION
from binaural_ssl.speech.phonemes import default_dictionary, encode_phones, PhonemeDictionary
import numpy as np
from rapidfuzz.distance import Levenshtein
from rapidfuzz.process import cdist

# Normalised phoneme distance above which a match is rejected as out of domain: the calibrated
# one of pure DOCKS with pocketsphinx (``binaural_ssl.speech.calibration``).
DEFAULT_REJECT_THRESHOLD = (CALIBRATION['pocketsphinx'].thresholds[False, 'per_frame']
                            .reject_threshold)


# DocksConfig's bounds (``binaural_ssl.ranges``; SpeechConfig and asr_bridge_node use them).
RANGES = {
    'reject_threshold': Range(0.0, 1.0, '', 'largest accepted normalised phoneme distance'),
    'nbest': Range(1, 100, '', 'N-best hypotheses kept from the recognizer'),
}


@dataclass(frozen=True)
class DocksConfig:
    """
    Matching configuration.

    Parameters
    ----------
    reject_threshold
        Largest accepted normalised distance (winning distance / phonemes of the sentence),
        0..1; 1.0 accepts everything (the paper's behaviour).
    nbest
        How many hypotheses of the list are used (the paper: 10; 1 = DOCKS on the 1-best).

    """

    reject_threshold: float = DEFAULT_REJECT_THRESHOLD
    nbest: int = 10

    def __post_init__(self) -> None:
        """Validate the ranges."""
        check_ranges(self, RANGES)


@dataclass(frozen=True)
class Match:
    """
    The outcome of matching one N-best list against the domain.

    ``sentence`` is the closest domain sentence (also when rejected; ``accepted`` says whether
    it is reported), ``distance`` the phoneme Levenshtein distance, ``normalized_distance`` that
    distance over the sentence's phoneme count, ``hypothesis_index`` which hypothesis was
    closest, ``confidence`` in 0..1 (see ``DocksMatcher.match``), ``reason`` why it was rejected.
    """

    sentence: str | None
    distance: int | None
    normalized_distance: float | None
    hypothesis_index: int | None
    confidence: float
    accepted: bool
    reason: str | None
    runner_up: str | None = None


class DocksMatcher:
    """
    Match recognizer hypotheses to the closest domain sentence in phoneme space.

    The domain's phoneme strings are computed once here, so matching an N-best list against
    1000 sentences is one ``rapidfuzz.process.cdist`` call (a few ms).

    Parameters
    ----------
    domain
        The domain sentences (normalised with ``binaural_ssl.domain.normalize_sentence``).
    config
        ``DocksConfig``; default rejects above ``DEFAULT_REJECT_THRESHOLD``.
    dictionary
        A ``PhonemeDictionary``; default the CMU dictionary of pocketsphinx.

    """

    def __init__(self, domain: list[str], *, config: DocksConfig | None = None,
                 dictionary: PhonemeDictionary | None = None) -> None:
        self.config = config if config is not None else DocksConfig()
        self.dictionary = dictionary if dictionary is not None else default_dictionary()
        sentences = [normalize_sentence(s) for s in domain]
        sentences = list(dict.fromkeys(s for s in sentences if s))
        if not sentences:
            raise DataFormatError('the domain holds no sentences')
        self.sentences = sentences
        self.encoded = [self.dictionary.encode(s) for s in sentences]
        self._lengths = np.array([max(len(e), 1) for e in self.encoded], dtype=np.float64)
        self._index: dict[str, int] | None = None

    def encode_hypotheses(self, hypotheses: list[str]) -> list[str]:
        """Return the phoneme strings of (normalised) hypotheses, empty ones removed."""
        texts = [normalize_sentence(h) for h in hypotheses[:self.config.nbest]]
        return [self.dictionary.encode(t) for t in texts if t]

    def distances(self, hypotheses: list[str]) -> np.ndarray:
        """Return the ``(n_hypotheses, n_sentences)`` int32 phoneme Levenshtein distances."""
        encoded = self.encode_hypotheses(hypotheses)
        if not encoded:
            return np.zeros((0, len(self.sentences)), dtype=np.int32)
        return cdist(encoded, self.encoded, scorer=Levenshtein.distance, dtype=np.int32,
                     workers=1)

    def distance_to(self, hypotheses: list[str], sentence: str,
                    phones: Sequence[str] | None = None) -> tuple[int | None, float]:
        """
        Return the phoneme distance of the closest hypothesis to a domain ``sentence``.

        With ``phones`` (a phone recognizer's ARPAbet output, the second witness of ``match``)
        the closer of the two witnesses counts: the smaller of the closest hypothesis's
        distance and the phones' distance. Returns ``(distance, normalised distance)``;
        ``(None, 1.0)`` without hypotheses (phones alone are not enough, as in ``match``).
        Raises ``DataFormatError`` when ``sentence`` is not a domain sentence.
        """
        index = self.index(sentence)
        encoded = self.encode_hypotheses(hypotheses)
        if not encoded:
            return None, 1.0
        # Only this sentence's column is needed, not the whole domain's (``distances``).
        target = self.encoded[index]
        d = min(Levenshtein.distance(e, target) for e in encoded)
        if phones:
            d = min(d, Levenshtein.distance(encode_phones(phones), target))
        return d, float(d / self._lengths[index])

    def index(self, sentence: str) -> int:
        """Return the position of a domain sentence (normalised first)."""
        if self._index is None:
            self._index = {s: i for i, s in enumerate(self.sentences)}
        try:
            return self._index[normalize_sentence(sentence)]
        except KeyError:
            raise DataFormatError(f'{sentence!r} is not a domain sentence') from None

    def phone_distances(self, phones: Sequence[str]) -> np.ndarray:
        """Return the ``(n_sentences,)`` Levenshtein distances of an ARPAbet phone sequence."""
        encoded = encode_phones(phones)
        return cdist([encoded], self.encoded, scorer=Levenshtein.distance, dtype=np.int32,
                     workers=1)[0]

    def _scores(self, hypotheses: list[str], phones: Sequence[str] | None
                ) -> tuple[np.ndarray, np.ndarray]:
        """Return ``(hypotheses x sentences distances, per-sentence score)`` of ``match``."""
        dist = self.distances(hypotheses)
        if dist.shape[0] == 0:
            return dist, np.zeros(0)
        per_sentence = dist.min(axis=0)
        if phones:
            return dist, (per_sentence + self.phone_distances(phones)) / self._lengths
        return dist, per_sentence.astype(np.float64)

    def shortlist(self, hypotheses: list[str], phones: Sequence[str] | None = None, *,
                  size: int) -> list[str]:
        """Return the ``size`` domain sentences ``match`` scores best, best first."""
        _, score = self._scores(hypotheses, phones)
        if score.size == 0:
            return []
        order = np.argsort(score, kind='stable')[:size]
        return [self.sentences[i] for i in order]

    def match(self, hypotheses: list[str], phones: Sequence[str] | None = None) -> Match:
        """
        Return the domain sentence closest to any of the hypotheses (paper Sec. III-C).

        Without ``phones`` the smallest phoneme distance wins (the paper); with ``phones``
        (a phone recognizer's ARPAbet output) the smallest ``d_nbest / n + d_phones / n``
        (module docstring). ``distance`` and ``normalized_distance`` are always the N-best's.
        The confidence is ``(1 - d_norm) * margin`` clipped to 0..1, where ``d_norm`` is the
        winner's normalised distance and ``margin = min(1, (d2 - d1) / 2 + 0.5)`` grows with
        the gap, in phonemes of the winner, between its score ``d1`` and the best score
        ``d2`` of any other sentence (0.5 for a tie).
        """
        dist, score = self._scores(hypotheses, phones)
        if dist.shape[0] == 0:
            return Match(None, None, None, None, 0.0, False, 'no hypothesis from the recognizer')
        per_sentence = dist.min(axis=0)
        best = int(np.argmin(score))
        d1 = int(per_sentence[best])
        hyp_index = int(np.argmin(dist[:, best]))
        norm = d1 / self._lengths[best]
        if len(score) > 1:
            others = score.copy()
            others[best] = np.inf
            second = int(np.argmin(others))
            gap = float(others[second] - score[best]) * (self._lengths[best] if phones else 1.0)
            runner_up = self.sentences[second]
        else:
            gap, runner_up = 2.0, None
        margin = min(1.0, gap / 2.0 + 0.5)
        confidence = float(np.clip((1.0 - norm) * margin, 0.0, 1.0))
        accepted = norm <= self.config.reject_threshold
        reason = None if accepted else (
            f'out of domain: normalised phoneme distance {norm:.2f} > threshold '
            f'{self.config.reject_threshold:.2f}')
        return Match(self.sentences[best], d1, float(norm), hyp_index, confidence, accepted,
                     reason, runner_up)
