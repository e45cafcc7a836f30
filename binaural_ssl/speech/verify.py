"""
Utterance verification for rejecting out-of-domain speech (an addition to the paper's DOCKS).

The utterance is decoded twice more: once constrained by the domain grammar (JSGF) and once
with pocketsphinx's unconstrained phone loop (``allphone``). For a domain sentence the grammar
path fits the audio almost as well as the free phone loop; for other speech the grammar forces
a poor path. The per-frame score gap ``(grammar - phone loop) / frames`` (pocketsphinx log
units, base 1.0001) is therefore high in domain and low outside it; ``SpeechPipeline`` rejects
an utterance whose gap is below ``min_gap`` (calibrated in ``binaural-ssl benchmark asr``).
"""

from dataclasses import dataclass
import math
from pathlib import Path
import threading

from binaural_ssl.errors import ModelError
from binaural_ssl.speech.engine import PocketSphinxConfig, PocketSphinxEngine
import numpy as np
import numpy.typing as npt

# Smallest accepted per-frame gap; calibrated jointly with DEFAULT_REJECT_THRESHOLD by
# `binaural-ssl benchmark asr --quick` on the train voices (README, "Rejection").
DEFAULT_MIN_GAP = 7.35
_LOG_BASE = math.log(1.0001)


@dataclass(frozen=True)
class Verification:
    """The grammar-constrained sentence and the per-frame score gap (see module docstring)."""

    grammar_sentence: str
    gap: float


class GrammarVerifier:
    """
    Score how well the domain grammar explains an utterance relative to a free phone loop.

    Parameters
    ----------
    domain
        Domain sentences (a grammar of them is built unless ``jsgf_path`` is given).
    jsgf_path
        A JSGF grammar of the domain, e.g. ``config/domain.jsgf``.

    """

    def __init__(self, domain: list[str], *, jsgf_path: str | None = None) -> None:
        import pocketsphinx

        model = Path(pocketsphinx.get_model_path())
        phone_lm = model / 'en-us/en-us-phone.lm.bin'
        if not phone_lm.is_file():
            raise ModelError(f'{phone_lm}: pocketsphinx phone language model missing')
        self._grammar = PocketSphinxEngine(
            PocketSphinxConfig(mode='jsgf', nbest=1, jsgf_path=jsgf_path), domain=domain)
        self._phones = pocketsphinx.Decoder(hmm=str(model / 'en-us/en-us'),
                                            allphone=str(phone_lm), lm=None,
                                            loglevel='FATAL', samprate=16000.0,
                                            maxhmmpf=3000)
        self._lock = threading.Lock()

    @staticmethod
    def _path_score(decoder, pcm: npt.NDArray[np.int16]) -> tuple[float, int, str]:
        decoder.reinit_feat()
        decoder.start_utt()
        decoder.process_raw(pcm.tobytes(), full_utt=True)
        decoder.end_utt()
        hyp = decoder.hyp()
        frames = max(int(decoder.n_frames()), 1)
        if hyp is None or hyp.score <= 0.0:
            return -math.inf, frames, ''
        return math.log(hyp.score) / _LOG_BASE, frames, ' '.join(hyp.hypstr.split())

    def verify(self, mono: npt.NDArray) -> Verification:
        """Return the verification of a 16 kHz mono ``(n,)`` utterance (float or int16)."""
        mono = np.asarray(mono)
        if mono.dtype != np.int16:
            mono = np.clip(np.round(mono * 32768.0), -32768, 32767).astype(np.int16)
        with self._lock:
            grammar, frames, sentence = self._path_score(self._grammar._decoder, mono)
            phones, _, _ = self._path_score(self._phones, mono)
        if not math.isfinite(grammar) or not math.isfinite(phones):
            return Verification(sentence, -math.inf)
        return Verification(sentence, (grammar - phones) / frames)
