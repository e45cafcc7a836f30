"""
CMU PocketSphinx 5 with its shipped en-US acoustic model, fully offline.

Three search modes:

- ``lm``: the general en-US trigram language model (the raw recognizer, "Sp + NG");
- ``jsgf``: a JSGF grammar of the domain ("Sp + FSG");
- ``words``: a uniform unigram language model over the domain's words (analog of "Go + WoLi").

``PocketSphinxEngine.best_path`` also scores given word sequences against an utterance (the
best of them by a grammar decode, with its acoustic score): utterance verification weighs the
domain grammar's path against the engine's own N-best with it (``binaural_ssl.speech.verify``).
"""

from dataclasses import dataclass
import math
from pathlib import Path
import re
import tempfile
import threading

from binaural_ssl.errors import ModelError, ParameterError
from binaural_ssl.model_files import pocketsphinx_model_dir
from binaural_ssl.ranges import check_ranges, Range
from binaural_ssl.speech.engines.base import (engine_pcm, ENGINE_SAMPLE_RATE_HZ, Hypothesis,
                                              PathScore, RecognizerEngine)
import numpy as np
import numpy.typing as npt


MODES = ('lm', 'jsgf', 'words')
# PocketSphinxConfig's bounds (``binaural_ssl.ranges``).
RANGES = {
    'nbest': Range(1, 100, '', 'hypotheses returned'),
    'maxhmmpf': Range(100, 100000, '', 'active HMMs per frame'),
    'maxwpf': Range(1, 1000, '', 'words per frame'),
    'pl_window': Range(0, 20, '', 'phone lookahead window'),
}


@dataclass(frozen=True)
class PocketSphinxConfig:
    """
    Configuration of the pocketsphinx engine.

    Parameters
    ----------
    mode
        ``lm`` (general language model), ``jsgf`` (grammar) or ``words`` (domain word list).
    jsgf_path
        Grammar file for ``mode='jsgf'``; ``None`` builds a grammar of the domain sentences.
    nbest
        Hypotheses returned (1..100).
    maxhmmpf, maxwpf, pl_window
        pocketsphinx pruning (defaults make decoding ~3x faster than pocketsphinx's own
        defaults at the same accuracy on our corpus).

    """

    mode: str = 'lm'
    jsgf_path: str | None = None
    nbest: int = 10
    maxhmmpf: int = 3000
    maxwpf: int = 5
    pl_window: int = 10

    def __post_init__(self) -> None:
        """Validate the values."""
        if self.mode not in MODES:
            raise ParameterError(f"mode must be one of 'lm', 'jsgf', 'words', got {self.mode!r}")
        check_ranges(self, RANGES)


MAX_GRAMMAR_SENTENCES = 10000
"""Largest domain pocketsphinx's grammar search takes: its cost grows with the domain, to
seconds and gigabytes per utterance beyond this (``binaural-ssl benchmark domain``)."""


def run_utterance(decoder, pcm: npt.NDArray[np.int16]) -> None:
    """Decode one whole utterance with a pocketsphinx decoder's active search."""
    # pocketsphinx 5.1 carries cepstral mean state across utterances: reset it so that each
    # utterance is decoded independently of the previous ones.
    decoder.reinit_feat()
    decoder.start_utt()
    decoder.process_raw(pcm.tobytes(), full_utt=True)
    decoder.end_utt()


def decode_segments(decoder, pcm: npt.NDArray[np.int16]) -> tuple[int, str, list]:
    """
    Decode one utterance (``run_utterance``) and return its best path's segments.

    Returns ``(frames, text, [(label, first frame, last frame, ln acoustic score)])``; text and
    segments are empty when the search found no path.
    """
    run_utterance(decoder, pcm)
    hyp = decoder.hyp()
    frames = max(int(decoder.n_frames()), 1)
    if hyp is None:
        return frames, '', []
    # The binding returns scores as logmath.exp(score); a zero is an underflow.
    segments = [(seg.word, int(seg.start_frame), int(seg.end_frame),
                 math.log(seg.ascore) if seg.ascore > 0.0 else -math.inf)
                for seg in decoder.seg()]
    return frames, ' '.join(hyp.hypstr.split()), segments


def sentences_jsgf(sentences: list[str]) -> str:
    """Return a JSGF grammar whose public rule is any one of the sentences."""
    body = '\n    | '.join(sentences)
    return f'#JSGF V1.0;\ngrammar domain;\npublic <sentence> = {body};\n'


def jsgf_words(grammar: str) -> set[str]:
    """Return the words (terminal tokens) of a JSGF grammar text, lower case."""
    text = re.sub(r'/\*.*?\*/|//[^\n]*', ' ', grammar, flags=re.S)
    text = re.sub(r'#JSGF[^;]*;|grammar\s+[^;]*;|import\s+[^;]*;|<[^>]*>|\{[^}]*\}|/[^/]*/',
                  ' ', text)
    return {w for w in re.findall(r"[a-z0-9']+", text.lower()) if w != 'public'}


def unigram_arpa(words: list[str]) -> str:
    """Return an ARPA language model with uniform unigrams over ``words`` (plus <s>, </s>)."""
    vocab = sorted(set(words))
    logp = -math.log10(len(vocab) + 1)
    lines = ['\\data\\', f'ngram 1={len(vocab) + 2}', '', '\\1-grams:',
             f'{logp:.4f} </s>', '-99.0000 <s> 0.0000']
    lines += [f'{logp:.4f} {w} 0.0000' for w in vocab]
    lines += ['', '\\end\\', '']
    return '\n'.join(lines)


class PocketSphinxEngine(RecognizerEngine):
    """
    CMU PocketSphinx 5 with its shipped en-US model (offline).

    Parameters
    ----------
    config
        ``PocketSphinxConfig``.
    domain
        Domain sentences; needed for ``mode='words'`` and for ``mode='jsgf'`` without a
        grammar file. Domain words missing from the dictionary are added with letter-to-sound
        phones.

    """

    name = 'pocketsphinx'
    calibration = 'pocketsphinx'
    scores_paths = True
    # Name of the search ``best_path`` adds to the decoder (replaced on every call).
    _ALTERNATIVES = 'alternatives'

    def __init__(self, config: PocketSphinxConfig | None = None, *,
                 domain: list[str] | None = None) -> None:
        self.config = config if config is not None else PocketSphinxConfig()
        import pocketsphinx

        model = pocketsphinx_model_dir()
        cfg = self.config
        kwargs = {'hmm': str(model / 'en-us/en-us'), 'loglevel': 'FATAL',
                  'maxhmmpf': cfg.maxhmmpf, 'maxwpf': cfg.maxwpf, 'pl_window': cfg.pl_window,
                  'samprate': float(ENGINE_SAMPLE_RATE_HZ)}
        self._lock = threading.Lock()
        if cfg.mode == 'lm':
            self._decoder = pocketsphinx.Decoder(
                dict=str(model / 'en-us/cmudict-en-us.dict'),
                lm=str(model / 'en-us/en-us.lm.bin'), **kwargs)
            return
        if cfg.mode == 'words' or cfg.jsgf_path is None:
            if not domain:
                raise ParameterError(f'mode {cfg.mode!r} needs the domain sentences')
        words = {w for s in (domain or []) for w in s.split()}
        grammar_text = None
        if cfg.mode == 'jsgf':
            if cfg.jsgf_path is not None:
                path = Path(cfg.jsgf_path)
                try:
                    grammar_text = path.read_text(encoding='utf-8')
                except (OSError, UnicodeDecodeError) as exc:
                    raise ModelError(f'{path}: cannot read the JSGF grammar ({exc})') from None
                words |= jsgf_words(grammar_text)
            else:
                if len(domain) > MAX_GRAMMAR_SENTENCES:
                    raise ParameterError(
                        f"pocketsphinx's domain grammar takes at most {MAX_GRAMMAR_SENTENCES} "
                        f'sentences, got {len(domain)}: use engine whisper for a domain this '
                        'large')
                grammar_text = sentences_jsgf(domain or [])
        # A dictionary of only the words the search can produce: pocketsphinx builds its
        # search over the whole dictionary, which costs ~5 s for the 134k-word CMU dict.
        from binaural_ssl.speech.phonemes import default_dictionary

        phonemes = default_dictionary()
        lines = []
        for word in sorted(words):
            for k, phones in enumerate(phonemes.pronunciations(word)):
                if phones:
                    lines.append(f"{word if k == 0 else f'{word}({k + 1})'} {' '.join(phones)}")
        with tempfile.TemporaryDirectory() as tmp:
            dict_path = Path(tmp) / 'domain.dict'
            dict_path.write_text('\n'.join(lines) + '\n', encoding='utf-8')
            search_path = Path(tmp) / ('domain.gram' if cfg.mode == 'jsgf' else 'words.arpa')
            search_path.write_text(grammar_text if cfg.mode == 'jsgf'
                                   else unigram_arpa(sorted(words)), encoding='utf-8')
            key = 'jsgf' if cfg.mode == 'jsgf' else 'lm'
            try:
                self._decoder = pocketsphinx.Decoder(dict=str(dict_path),
                                                     **{key: str(search_path)}, **kwargs)
            except (RuntimeError, ValueError) as exc:
                raise ModelError(f'pocketsphinx cannot build the {cfg.mode} search '
                                 f'({exc})') from None

    @classmethod
    def general(cls, *, nbest: int) -> 'PocketSphinxEngine':
        """Return the domain-independent recognizer: the general en-US LM, ``nbest`` kept."""
        return cls(PocketSphinxConfig(mode='lm', nbest=nbest))

    def _decode(self, pcm: npt.NDArray[np.int16]) -> list[Hypothesis]:
        with self._lock:
            decoder = self._decoder
            run_utterance(decoder, pcm)
            best = decoder.hyp()
            out: list[Hypothesis] = []
            seen: set[str] = set()
            if self.config.nbest > 1:
                try:
                    iterator = decoder.nbest()
                except (RuntimeError, ValueError):
                    iterator = None
                for entry in iterator or ():
                    if len(out) >= self.config.nbest:
                        break
                    if entry is None:  # pocketsphinx 5.1 may yield None entries
                        continue
                    text = ' '.join(entry.hypstr.split())
                    if text and text not in seen:
                        seen.add(text)
                        out.append(Hypothesis(text, _ln(entry.score)))
            best_text = ' '.join(best.hypstr.split()) if best is not None else ''
            if best_text and best_text not in seen:
                # The Viterbi best always comes first; it takes the top lattice score.
                score = out[0].score if out else _ln(best.score)
                out.insert(0, Hypothesis(best_text, score))
            elif best_text:
                out.sort(key=lambda h: h.text != best_text)
            return out[:self.config.nbest]

    def best_path(self, audio: npt.NDArray, sentences: list[str]) -> PathScore | None:
        """
        Return the best of ``sentences`` for a mono 16 kHz utterance, with its acoustic score.

        A grammar of exactly these word sequences is decoded with this engine's dictionary
        (the whole CMU dictionary in ``mode='lm'``, so any N-best of it can be scored), then
        the engine's own search is restored. ``None`` without sentences, when a word is not
        in the dictionary or when no path is found.
        """
        from binaural_ssl.domain import normalize_sentence

        pcm = engine_pcm(audio)
        sentences = list(dict.fromkeys(t for t in (normalize_sentence(s) for s in sentences) if t))
        if not sentences:
            return None
        with self._lock:
            decoder = self._decoder
            own = decoder.current_search()
            try:
                decoder.add_jsgf_string(self._ALTERNATIVES, sentences_jsgf(sentences))
                decoder.activate_search(self._ALTERNATIVES)
            except (RuntimeError, ValueError, KeyError):
                decoder.activate_search(own)
                return None
            try:
                decoded = decode_segments(decoder, pcm)
            finally:
                decoder.activate_search(own)
        return PathScore.of_decode(*decoded)


def _ln(linear_score: float) -> float:
    # The Python binding returns logmath.exp(score); report the natural log.
    return math.log(linear_score) if linear_score > 0 else -math.inf
