"""
What a dialogue manager changes while the ASR bridge runs: the domain, and muting (issue 30).

No rclpy: ``binaural_ssl.nodes.asr_services`` puts these behind the node's services and
parameter, and their ``status`` goes into ``/asr/status``.

- :class:`DomainControl`: a new domain file is read and checked here (``load_domain``: a bad
  file is refused in one line, the old domain stays), then sent to the recognizer as a
  ``DomainSwap``, which takes it between two utterances (utterances detected before the swap
  keep the old domain; ``SpeechPipeline.with_domain`` loads no model). The recognizer
  acknowledges each swap (``applied``); until then the swap is pending.
- :class:`MuteGate`: while muted, audio is still read (counted, and through the detector,
  whose noise floor keeps up) but no utterance that overlaps muted time is recognized: it is
  counted and gets no ``/asr/result``.
"""

import math
import threading

from binaural_ssl.domain import load_domain
from binaural_ssl.errors import AuditionError
from binaural_ssl.speech.worker import DomainSwap


class DomainControl:
    """
    The bridge's domain: the one in use, the swaps asked for, their outcomes.

    ``path`` names the file of the domain given at start-up ('' = the package default).
    """

    def __init__(self, sentences: list[str], path: str) -> None:
        self._lock = threading.Lock()
        self._requested = 0                       # serial of the last swap sent
        self._applied = 0                         # serial of the domain in use
        self._waiting: dict[int, tuple[str, int]] = {}
        self.in_use = (path, len(sentences))
        self.swaps = 0
        self.refused = 0
        self.error: str | None = None

    def request(self, path: str, recognizer) -> tuple[bool, str]:
        """
        Read ``path`` ('' = the default domain) and send it to ``recognizer``.

        Return ``(sent, one line)``; a file that cannot be read or holds no valid domain, or
        a recognizer that cannot take it now, is refused and the old domain stays.
        """
        try:
            sentences = load_domain(path or None)
        except AuditionError as exc:
            return self._refuse(str(exc))
        with self._lock:
            serial = self._requested + 1
            why = recognizer.swap_domain(DomainSwap(serial, sentences))
            if why is None:
                self._requested = serial
                self._waiting[serial] = (path, len(sentences))
        if why is not None:
            return self._refuse(why)
        return True, (f'{len(sentences)} domain sentences from {path or "the default domain"} '
                      'for the utterances detected from now on')

    def _refuse(self, why: str) -> tuple[bool, str]:
        with self._lock:
            self.refused += 1
            self.error = why
        return False, f'domain refused, the old one stays: {why}'

    def applied(self, serial: int, error: str | None) -> tuple[bool, str]:
        """
        Take the recognizer's answer to swap ``serial``; return ``(applied, one line)``.

        A recognizer rebuilt after a restart answers with the serial of the domain it was
        built with, which settles every swap before it.
        """
        with self._lock:
            entry = self._waiting.pop(serial, None)
            for older in [s for s in self._waiting if s < serial]:
                entry = entry or self._waiting[older]
                del self._waiting[older]
            if entry is None:
                return True, ''
            if error is not None:
                self.refused += 1
                self.error = error
                return False, f'the recognizer refused the domain {entry[0]!r}, the old one ' \
                              f'stays: {error}'
            self._applied = max(self._applied, serial)
            self.in_use = entry
            self.swaps += 1
            self.error = None
        return True, f'recognizing {entry[1]} domain sentences from ' \
                     f'{entry[0] or "the default domain"}'

    @property
    def status(self) -> dict:
        """Return the ``/asr/status`` fields of the domain."""
        with self._lock:
            return {'domain_path': self.in_use[0], 'domain_sentences': self.in_use[1],
                    'domain_pending': bool(self._waiting), 'domain_swaps': self.swaps,
                    'domain_refused': self.refused, 'domain_error': self.error}


class MuteGate:
    """
    Mute and unmute recognition; count what is heard while muted.

    It keeps the utterance detector's clock (``heard``: the seconds of every chunk pushed into
    it; ``new_stream``: a new detector starts at 0), so that mute and unmute fall between two
    chunks on the times the detector gives its utterances: one is recognized only when it lies
    wholly in unmuted time (with the detector's padding), i.e. it starts after the last unmute
    and, while muted, ended before the mute.
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self.muted = False
        self._now_s = 0.0
        self._muted_at_s = math.inf
        self._unmuted_at_s = -math.inf
        self.chunks = 0
        self.seconds = 0.0
        self.utterances = 0

    def set_muted(self, muted: bool) -> str:
        """Mute or unmute from the next chunk on; return one line saying what changed."""
        with self._lock:
            if muted == self.muted:
                return 'already muted' if muted else 'not muted'
            self.muted = muted
            if muted:
                self._muted_at_s = self._now_s
            else:
                self._unmuted_at_s, self._muted_at_s = self._now_s, math.inf
        return ('muted: audio is counted, not recognized' if muted
                else 'unmuted: recognizing the utterances that start from now on')

    def heard(self, seconds: float) -> None:
        """Account for a chunk of ``seconds`` pushed into the detector (counted when muted)."""
        with self._lock:
            self._now_s += seconds
            if self.muted:
                self.chunks += 1
                self.seconds += seconds

    def new_stream(self) -> None:
        """Restart the clock at 0 for a new detector: all of it is muted or not so far."""
        with self._lock:
            self._now_s = 0.0
            self._unmuted_at_s = -math.inf
            self._muted_at_s = 0.0 if self.muted else math.inf

    def admits(self, start_s: float, end_s: float) -> bool:
        """Return whether an utterance (detector times) may be recognized; else count it."""
        with self._lock:
            admitted = start_s >= self._unmuted_at_s and end_s <= self._muted_at_s
            self.utterances += not admitted
        return admitted

    @property
    def status(self) -> dict:
        """Return the ``/asr/status`` fields of muting."""
        with self._lock:
            return {'muted': self.muted, 'muted_chunks': self.chunks,
                    'muted_s': round(self.seconds, 3), 'muted_utterances': self.utterances}
