"""
Speech material: offline text-to-speech voices from Debian's packages, cached on disk.

The paper plays TIMIT-CTS sentences from loudspeakers (Sec. III-C); here the talkers are
offline synthetic voices (flite, festival, espeak-ng) reading the domain sentences of
``config/domain_sentences.txt``. Synthesis results are cached as flac files under
``.cache/tts`` (of the source tree; elsewhere ``~/.cache/binaural_ssl/tts``; the environment
variable ``BINAURAL_SSL_CACHE_DIR`` overrides the ``.cache`` folder).

A small set of pre-synthesized utterances ships in ``binaural_ssl/data/utterances/`` with a
``manifest.json``, so tests and the demo run where no TTS is installed. Voices and sentences
are split into a training and a held-out evaluation part (``VOICE_SPLIT``,
``sentence_split``), so that SSL and ASR can evaluate on voices and sentences they were not
trained on.
"""

from dataclasses import dataclass
import hashlib
import json
import os
from pathlib import Path
import shutil
import subprocess
import tempfile
from typing import Iterable, Iterator

from binaural_ssl.domain import normalize_sentence
from binaural_ssl.errors import AudioFormatError, DataFormatError, ModelError, ParameterError
from binaural_ssl.lab.sim.cache import cache_root
import numpy as np
import numpy.typing as npt


class TTSUnavailableError(ModelError):
    """A voice's synthesizer is not installed (or failed) and no shipped file has the text."""


@dataclass(frozen=True)
class Voice:
    """
    One offline voice.

    Attributes
    ----------
    name : str
        The name used everywhere (``VOICES``).
    engine : str
        ``flite``, ``festival`` or ``espeak-ng``.
    engine_voice : str
        The engine's own name of the voice.
    gender : str
        ``male`` or ``female``.
    split : str
        ``train`` or ``eval`` (held out from training).
    package : str
        The Debian package that provides it.

    """

    name: str
    engine: str
    engine_voice: str
    gender: str
    split: str
    package: str


_VOICE_LIST = (
    Voice('flite_kal', 'flite', 'kal16', 'male', 'train', 'flite'),
    Voice('flite_awb', 'flite', 'awb', 'male', 'train', 'flite'),
    Voice('flite_slt', 'flite', 'slt', 'female', 'train', 'flite'),
    Voice('festival_kal_diphone', 'festival', 'kal_diphone', 'male', 'train',
          'festvox-kallpc16k'),
    Voice('espeak_en_us_m3', 'espeak-ng', 'en-us+m3', 'male', 'train', 'espeak-ng'),
    Voice('flite_rms', 'flite', 'rms', 'male', 'eval', 'flite'),
    Voice('festival_slt_hts', 'festival', 'cmu_us_slt_arctic_hts', 'female', 'eval',
          'festvox-us-slt-hts'),
    Voice('espeak_en_us_f3', 'espeak-ng', 'en-us+f3', 'female', 'eval', 'espeak-ng'),
)

VOICE_INFO: dict[str, Voice] = {voice.name: voice for voice in _VOICE_LIST}
VOICES: tuple[str, ...] = tuple(VOICE_INFO)
"""All voices (8: 5 male, 3 female; flite, festival diphone and HTS, espeak-ng)."""
VOICE_SPLIT: dict[str, str] = {voice.name: voice.split for voice in _VOICE_LIST}
"""Voice name -> ``train`` or ``eval``."""
TRAIN_VOICES = tuple(v for v in VOICES if VOICE_SPLIT[v] == 'train')
EVAL_VOICES = tuple(v for v in VOICES if VOICE_SPLIT[v] == 'eval')

EVAL_SENTENCE_EVERY = 5
"""``sentence_split`` holds out every 5th sentence (indices 0, 5, 10, ...) for evaluation."""

UTTERANCES_DIR = Path(__file__).resolve().parents[2] / 'data' / 'utterances'
MANIFEST_NAME = 'manifest.json'
_TIMEOUT_S = 60.0
HESITATION = '|'
HESITATION_S = 0.35
"""A ``|`` in a text to synthesize is a pause this long (a talker hesitating mid-sentence)."""
_TRIM_MARGIN_S = 0.05


@dataclass(frozen=True)
class Utterance:
    """
    A shipped pre-synthesized utterance.

    Attributes
    ----------
    text : str
        The sentence (normalised).
    voice : str
        The voice name.
    path : pathlib.Path
        Its 16 kHz mono flac file.
    split : str
        ``train`` or ``eval`` (the voice's split; eval utterances also use held-out
        sentences).

    """

    text: str
    voice: str
    path: Path
    split: str = 'train'


def sentence_split(sentences: Iterable[str]) -> tuple[list[str], list[str]]:
    """Split sentences into ``(train, eval)``: every 5th (index 0, 5, ...) is held out."""
    sentences = list(sentences)
    held_out = [s for i, s in enumerate(sentences) if i % EVAL_SENTENCE_EVERY == 0]
    train = [s for i, s in enumerate(sentences) if i % EVAL_SENTENCE_EVERY != 0]
    return train, held_out


def default_cache_dir() -> Path:
    """Return the TTS cache folder (see the module docstring)."""
    return cache_root() / 'tts'


def validate_voice(voice: str) -> Voice:
    """Return the voice's description, or raise ``ParameterError`` listing the voices."""
    info = VOICE_INFO.get(str(voice))
    if info is None:
        raise ParameterError(f'unknown voice {voice!r}; voices: {", ".join(VOICES)}')
    return info


def _validate_text(text: str) -> str:
    if not isinstance(text, str):
        raise ParameterError(f'text must be a string, got {type(text).__name__}')
    normalised = normalize_sentence(text)
    if not normalised:
        raise ParameterError(f'text to synthesize has no words: {text!r}')
    if len(normalised) > 500:
        raise ParameterError(f'text to synthesize must be at most 500 characters, '
                             f'got {len(normalised)}')
    return normalised


def voice_available(voice: str) -> bool:
    """Return True when the voice's synthesizer is installed on this machine."""
    info = validate_voice(voice)
    if info.engine == 'flite':
        return shutil.which('flite') is not None
    if info.engine == 'festival':
        if shutil.which('text2wave') is None:
            return False
        roots = [Path('/usr/share/festival/voices'), Path('/usr/lib/festival/voices')]
        return any(any(root.glob(f'*/{info.engine_voice}')) for root in roots if root.is_dir())
    return shutil.which('espeak-ng') is not None


def _command(info: Voice, text: str, out_wav: Path, text_file: Path) -> list[str]:
    if info.engine == 'flite':
        return ['flite', '-voice', info.engine_voice, '-t', text, '-o', str(out_wav)]
    if info.engine == 'festival':
        text_file.write_text(text + '\n', encoding='utf-8')
        return ['text2wave', '-eval', f'(voice_{info.engine_voice})', str(text_file),
                '-o', str(out_wav)]
    return ['espeak-ng', '-v', info.engine_voice, '-w', str(out_wav), text]


def trim_silence(mono: npt.NDArray[np.float32], *, sample_rate_hz: int,
                 margin_s: float = _TRIM_MARGIN_S) -> npt.NDArray[np.float32]:
    """Cut leading and trailing silence (below -50 dB of the peak), keeping a small margin."""
    threshold = np.max(np.abs(mono)) * 10.0 ** (-50.0 / 20.0)
    loud = np.flatnonzero(np.abs(mono) > threshold)
    if loud.size == 0:
        return mono
    margin = int(round(margin_s * sample_rate_hz))
    return mono[max(0, loud[0] - margin):min(mono.size, loud[-1] + margin + 1)]


def _read_mono(path: Path) -> tuple[npt.NDArray[np.float32], int]:
    import soundfile

    try:
        data, rate = soundfile.read(str(path), dtype='float32', always_2d=True)
    except (RuntimeError, soundfile.LibsndfileError) as exc:
        raise AudioFormatError(f'{path}: not a readable audio file ({exc})') from None
    if data.shape[0] == 0 or not np.any(data):
        raise AudioFormatError(f'{path}: the file holds no sound')
    return np.ascontiguousarray(data.mean(axis=1), dtype=np.float32), int(rate)


def cache_path(text: str, *, voice: str, cache_dir: str | Path | None = None) -> Path:
    """Return where the synthesis of ``text`` by ``voice`` is cached."""
    normalised = _validate_text(text)
    validate_voice(voice)
    digest = hashlib.sha1(normalised.encode('utf-8')).hexdigest()[:16]
    root = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    return root / voice / f'{digest}.flac'


def synthesize(text: str, *, voice: str, cache_dir: str | Path | None = None
               ) -> tuple[npt.NDArray[np.float32], int]:
    """
    Synthesize a sentence with an offline voice (cached on disk).

    Parameters
    ----------
    text : str
        The sentence; it is normalised (lower case, no punctuation) first.
    voice : str
        One of ``VOICES``.
    cache_dir : str or pathlib.Path or None
        Cache folder; None = ``default_cache_dir()``.

    Returns
    -------
    tuple
        ``(mono, rate_hz)``: ``(frames,)`` float32 with leading/trailing silence trimmed to
        50 ms, at the voice's own rate (8-32 kHz). A text with ``HESITATION`` marks is
        synthesized in parts joined by ``HESITATION_S`` of silence.

    Raises
    ------
    TTSUnavailableError
        The synthesizer is not installed or failed.

    """
    if isinstance(text, str) and HESITATION in text:
        parts = [synthesize(part, voice=voice, cache_dir=cache_dir)
                 for part in text.split(HESITATION)]
        gap = np.zeros(int(round(HESITATION_S * parts[0][1])), np.float32)
        return np.concatenate([x for mono, _ in parts for x in (gap, mono)][1:]), parts[0][1]
    normalised = _validate_text(text)
    info = validate_voice(voice)
    cached = cache_path(normalised, voice=voice, cache_dir=cache_dir)
    if cached.is_file():
        try:
            return _read_mono(cached)
        except AudioFormatError:
            cached.unlink(missing_ok=True)   # a torn cache file: synthesize again
    if not voice_available(voice):
        raise TTSUnavailableError(
            f'voice {voice!r} needs {info.engine} with its voice {info.engine_voice!r} '
            f'(Debian package {info.package}); it is not installed')
    with tempfile.TemporaryDirectory(prefix='binaural_ssl_tts_') as tmp:
        out_wav = Path(tmp) / 'out.wav'
        command = _command(info, normalised, out_wav, Path(tmp) / 'text.txt')
        try:
            done = subprocess.run(command, capture_output=True, timeout=_TIMEOUT_S, check=False)
        except (OSError, subprocess.TimeoutExpired) as exc:
            raise TTSUnavailableError(f'voice {voice!r}: {info.engine} failed ({exc})') from None
        if done.returncode != 0 or not out_wav.is_file():
            message = done.stderr.decode('utf-8', 'replace').strip().splitlines()
            raise TTSUnavailableError(
                f'voice {voice!r}: {info.engine} exited with {done.returncode}'
                + (f' ({message[-1]})' if message else ''))
        mono, rate = _read_mono(out_wav)
    mono = trim_silence(mono, sample_rate_hz=rate)
    _write_flac(cached, mono, rate)
    return mono, rate


def _write_flac(path: Path, mono: npt.NDArray[np.float32], rate: int) -> None:
    """Write atomically (a temporary file renamed), so parallel runs never see a torn file."""
    import soundfile

    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f'.{path.stem}.{os.getpid()}.tmp.flac')
    soundfile.write(str(tmp), np.clip(mono, -1.0, 1.0), rate, subtype='PCM_16', format='FLAC')
    os.replace(tmp, path)


def load_manifest(directory: str | Path | None = None) -> dict:
    """Read the shipped utterances' ``manifest.json`` (``DataFormatError`` if malformed)."""
    directory = Path(directory) if directory is not None else UTTERANCES_DIR
    path = directory / MANIFEST_NAME
    if not path.is_file():
        raise DataFormatError(f'{path}: no manifest of shipped utterances')
    try:
        manifest = json.loads(path.read_text(encoding='utf-8'))
        entries = manifest['utterances']
        for entry in entries:
            missing = [key for key in ('file', 'text', 'voice') if key not in entry]
            if missing:
                raise KeyError(f'an utterance lacks {", ".join(missing)}')
    except (ValueError, KeyError, TypeError) as exc:
        raise DataFormatError(f'{path}: malformed manifest ({exc})') from None
    return manifest


def shipped_utterances(directory: str | Path | None = None) -> list[Utterance]:
    """Return the pre-synthesized utterances shipped with the package (see module docstring)."""
    directory = Path(directory) if directory is not None else UTTERANCES_DIR
    manifest = load_manifest(directory)
    result = []
    for entry in manifest['utterances']:
        path = directory / entry['file']
        if not path.is_file():
            raise DataFormatError(f'{directory / MANIFEST_NAME}: lists {entry["file"]}, '
                                  f'which is missing')
        result.append(Utterance(normalize_sentence(entry['text']), entry['voice'], path,
                                entry.get('split', VOICE_SPLIT.get(entry['voice'], 'train'))))
    return result


def load_utterance(utterance: Utterance) -> tuple[npt.NDArray[np.float32], int]:
    """Read a shipped utterance as ``(mono float32 (frames,), rate_hz)``."""
    return _read_mono(utterance.path)


def find_audio(text: str, *, voice: str, cache_dir: str | Path | None = None,
               allow_synthesis: bool = True) -> tuple[npt.NDArray[np.float32], int]:
    """Return the audio of ``text`` by ``voice``: a shipped file if there is one, else TTS."""
    normalised = _validate_text(text)
    validate_voice(voice)
    for utterance in _shipped_index().get((normalised, voice), []):
        return load_utterance(utterance)
    if not allow_synthesis:
        raise TTSUnavailableError(f'no shipped utterance of {normalised!r} by {voice!r}')
    return synthesize(normalised, voice=voice, cache_dir=cache_dir)


_SHIPPED_INDEX: dict | None = None


def _shipped_index() -> dict:
    global _SHIPPED_INDEX
    if _SHIPPED_INDEX is None:
        index: dict = {}
        try:
            for utterance in shipped_utterances():
                index.setdefault((utterance.text, utterance.voice), []).append(utterance)
        except DataFormatError:
            index = {}
        _SHIPPED_INDEX = index
    return _SHIPPED_INDEX


def corpus_audio(sentences: Iterable[str], voices: Iterable[str], *,
                 cache_dir: str | Path | None = None, skip_missing: bool = False
                 ) -> Iterator[tuple[str, str, npt.NDArray[np.float32], int]]:
    """
    Yield ``(text, voice, mono float32 (frames,), rate_hz)`` for every sentence and voice.

    Shipped files are used when they hold the pair, else the voice synthesizes (cached).
    With ``skip_missing`` pairs that can be neither loaded nor synthesized are skipped;
    otherwise they raise ``TTSUnavailableError``.
    """
    voices = [validate_voice(v).name for v in voices]
    for sentence in sentences:
        text = _validate_text(sentence)
        for voice in voices:
            try:
                mono, rate = find_audio(text, voice=voice, cache_dir=cache_dir)
            except TTSUnavailableError:
                if skip_missing:
                    continue
                raise
            yield text, voice, mono, rate
