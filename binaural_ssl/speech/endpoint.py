"""
Early end of utterance: commit a recognition at a short pause when the evidence says it is safe.

The detector's fixed end (``DetectorConfig.end_silence_s``, 0.5 s of silence) is most of the
wait between the end of a sentence and its answer. With ``early_pause_s`` the detector also
snapshots an open utterance after a short pause; the bridge recognizes the snapshot at once
(speculatively, when the recognizer is idle) and ``Endpointer.settle`` commits it, ending the
utterance there (``UtteranceDetector.commit``), when ``EarlyCommitRule`` finds it safe and no
speech came since the snapshot. Otherwise the snapshot's recognition is a partial result and
the utterance ends, and is recognized again, at the long pause as before. The rule keeps the
long pause for every open case: a sentence that begins a longer domain sentence ("go to the
kitchen" / "go to the kitchen and wait") is never committed early.

No rclpy: ``binaural_ssl.nodes.asr_bridge_node`` holds one ``Endpointer``.
"""

from dataclasses import dataclass, replace
import math
import threading
from typing import Callable

from binaural_ssl.domain import normalize_sentence
from binaural_ssl.ranges import Range

RANGES = {
    'early_end_pause_s': Range(0.0, 5.0, 's', 'pause after which an utterance is recognized '
                               'and may end early (0 = off: the long pause only)'),
    'early_end_min_margin': Range(-100.0, 100.0, 'nat per token',
                                  "smallest N-best margin of an early end: the sentence's fit "
                                  "against the recognizer's best reading outside the domain"),
    'partial_every_s': Range(0.0, 120.0, 's', 'interval of the partial results while an '
                             'utterance lasts (0 = at its pauses only)'),
}
EARLY_PAUSE_S = 0.15
"""The default ``early_end_pause_s``."""
EARLY_MIN_MARGIN = 0.15
"""The default ``early_end_min_margin``: the sentence must fit better than any reading outside
the domain (on the benchmark's playlist the recognizer's exact first readings had 0.17-1.1)."""
PAUSE, RUNNING = 'pause', 'running'
SNAPSHOTS = (PAUSE, RUNNING)
"""The ``kind`` of the detector's snapshots of an open utterance (``speech.detector``)."""
HELD = 'held'
"""The ``kind`` of a whole utterance that its pause snapshot's recognition answers."""
RESULT = 'result'
EARLY = 'early'
PARTIAL = 'partial'


def open_sentences(domain: list[str]) -> frozenset[str]:
    """Return the (normalised) domain sentences that a longer domain sentence begins with."""
    sentences = {normalize_sentence(s) for s in domain}
    return frozenset(s for s in sentences
                     if any(other.startswith(s + ' ') for other in sentences))


@dataclass(frozen=True)
class EarlyCommitRule:
    """
    When a snapshot's recognition may end its utterance: ``why_not`` gives None.

    The running best must be complete and certain: accepted, exactly the recognizer's first
    reading (phoneme distance 0), not the beginning of a longer domain sentence
    (``open_sentences``), and its N-best margin at least ``min_margin`` (a margin not computed
    fails).
    """

    open_sentences: frozenset
    min_margin: float = EARLY_MIN_MARGIN

    @classmethod
    def for_domain(cls, domain: list[str], *, min_margin: float = EARLY_MIN_MARGIN):
        """Return the rule for ``domain``."""
        return cls(open_sentences(domain), float(min_margin))

    def why_not(self, result: dict) -> str | None:
        """Return why the recognition ``result`` (an ``/asr/result`` dict) is not safe, or None."""
        sentence = result.get('sentence')
        if sentence is None or result.get('status', 'accepted') != 'accepted':
            return 'not accepted'
        first = (result.get('hypotheses') or [''])[0]
        if result.get('normalized_distance') != 0 or normalize_sentence(first) != sentence:
            return 'not what the recognizer read first'
        if sentence in self.open_sentences:
            return 'a longer domain sentence begins with it'
        margin = result.get('nbest_margin')
        if margin is None or not math.isfinite(margin) or margin < self.min_margin:
            return f'N-best margin {margin} below {self.min_margin:g}'
        return None


@dataclass
class _Snapshot:
    """The pause snapshot being recognized: the utterance it may stand for."""

    key: float            # its start on the node clock, ms (as in its result)
    detector: object
    utterance: object     # the detector's snapshot
    result: dict | None = None      # its recognition, held while the utterance is open

    def stands_for(self, utterance, detector) -> bool:
        """Return True when ``utterance`` (whole) is this snapshot's with no speech after it."""
        return (detector is self.detector and utterance.start_s == self.utterance.start_s
                and getattr(utterance, 'speech_end_s', False)
                == getattr(self.utterance, 'speech_end_s', None))


class Endpointer:
    """
    The bridge's utterance detector behind a lock, and the fate of each recognition of it.

    ``push`` runs on the audio thread, ``settle`` on the one that hears the recognizer; a
    commit must see the detector as it is then. A pause snapshot is taken only while the
    recognizer is idle (``push(idle=...)``) and is recognized once: if the utterance goes on
    without a commit and no speech comes after the snapshot, its recognition is the whole
    utterance's result (``RESULT``) when the long pause ends it, which is then never
    recognized again; only speech after the snapshot costs a second recognition. A whole
    utterance that waits for its snapshot's recognition is answered by it (or by its drop)
    whatever comes first: a new stream (``restart``), the next utterance's snapshot.
    """

    def __init__(self, detector_factory: Callable, *, sample_rate_hz: int,
                 rule: EarlyCommitRule | None = None, **detector_kwargs) -> None:
        self._factory = lambda: detector_factory(sample_rate_hz=sample_rate_hz,
                                                 **detector_kwargs)
        self.rule = rule
        self._lock = threading.Lock()
        self._detector = self._factory()
        self._snapshot: _Snapshot | None = None
        # Whole utterances waiting for their snapshot's recognition: its key -> (start, end).
        self._waiting: dict[float, tuple[float, float]] = {}

    def push(self, audio, *, anchor_s: float, idle: bool = True) -> tuple[list, list]:
        """
        Push audio (its first sample at ``anchor_s``); return ``(to recognize, to publish)``.

        To recognize: the detector's utterances and, when ``idle``, its snapshots; a whole
        utterance that a snapshot's recognition stands for comes as ``kind`` ``HELD``, not to
        be recognized (``to publish`` gets its result, as ``settle`` gives them, when that
        recognition is already in).
        """
        with self._lock:
            detector, out, ready = self._detector, [], []
            for u in detector.push(audio):
                kind = getattr(u, 'kind', 'final')
                snap = self._snapshot
                if kind == PAUSE and idle:
                    self._snapshot = _Snapshot(round(anchor_s + float(u.start_s), 3), detector, u)
                elif kind == 'final' and snap is not None and snap.stands_for(u, detector):
                    whole = (anchor_s + float(u.start_s), anchor_s + float(u.end_s))
                    out.append(replace(u, kind=HELD))
                    self._snapshot = None
                    if snap.result is None:
                        self._waiting[snap.key] = whole   # its snapshot's recognition answers
                    else:
                        ready.append(_standing(snap.result, whole))
                    continue
                elif kind != 'final' and not idle:
                    continue
                out.append(u)
            return out, ready

    def restart(self) -> list:
        """End the stream: return the open utterance (``flush``) and start a new detector."""
        with self._lock:
            utterances = self._detector.flush()
            self._detector = self._factory()
            self._snapshot = None
            return utterances

    def settle(self, result: dict) -> list[tuple[str, dict]]:
        """
        Return where a recognition goes: ``[(RESULT | EARLY | PARTIAL, the dict to publish)]``.

        A whole utterance's result is final (``final`` True, ``early`` False). A pause
        snapshot's result that the rule finds safe ends its utterance if the detector agrees
        (no speech since): the utterance's result, ``early`` True. If the long pause has
        ended the utterance meanwhile with no speech since, it is its result. Otherwise it is
        a partial result (``final`` False, ``sentence`` null, the running best in
        ``candidate``, ``outcome`` what the recognition said, ``early_end`` why it did not end
        there), held to stand for the utterance if no speech comes. A snapshot dropped
        unrecognized gives nothing (or its utterance's drop, if that waits for it).
        """
        kind = result.get('kind', 'final')
        if kind == 'final':
            return [(RESULT, dict(result, final=True, early=False))]
        with self._lock:
            snap, key = self._snapshot, round(float(result['start_s']), 3)
            if kind == PAUSE and key in self._waiting:
                return [_standing(result, self._waiting.pop(key))]
            mine = kind == PAUSE and snap is not None and snap.key == key
            if str(result.get('reason') or '').startswith('dropped'):
                if mine:
                    self._snapshot = None
                return []
            why = 'a running snapshot' if kind != PAUSE else (
                'off' if self.rule is None else self.rule.why_not(result))
            if why is None and not (mine and snap.detector is self._detector
                                    and self._detector.commit(snap.utterance)):
                why = 'speech went on'
            if why is None:
                self._snapshot = None
                return [(EARLY, dict(result, final=True, early=True))]
            if mine:
                snap.result = result
        return [(PARTIAL, dict(result, sentence=None, candidate=result.get('candidate'),
                               final=False, outcome=result.get('status'), status=PARTIAL,
                               early_end=why))]


def _standing(result: dict, whole: tuple[float, float]) -> tuple[str, dict]:
    """Return a snapshot's recognition as the result of the whole utterance ``(start, end)``."""
    return RESULT, dict(result, start_s=round(whole[0], 3), end_s=round(whole[1], 3),
                        final=True, early=False)
