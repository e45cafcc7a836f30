"""
``binaural-ssl synthesize``: synthesize the domain corpus with the offline voices (cached).

``synthesize [--domain SENTENCES.txt] [--voices V ...] [--split all|train|eval]
[--cache-dir DIR] [--limit N] [--list]``: every sentence by every voice into the TTS cache
(``.cache/tts``), with a progress line per item on stderr. ``--split`` picks the voices and
sentences of the training or the held-out part (``binaural_ssl.lab.sim.tts``).
"""

import argparse
import sys
import time

from binaural_ssl.errors import ParameterError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the options of ``synthesize``."""
    parser.add_argument('--domain', help='domain sentences (default: the package domain)')
    parser.add_argument('--voices', nargs='+', metavar='VOICE',
                        help='voices to use (default: all voices of the split)')
    parser.add_argument('--split', choices=('all', 'train', 'eval'), default='all',
                        help='training or held-out voices and sentences (default all)')
    parser.add_argument('--cache-dir', help='cache folder (default .cache/tts)')
    parser.add_argument('--limit', type=int, default=None,
                        help='synthesize at most this many sentences (for a quick check)')
    parser.add_argument('--list', action='store_true', help='list the voices and exit')


def run(args: argparse.Namespace) -> int:
    """Synthesize every (sentence, voice) pair not yet cached, reporting progress."""
    from binaural_ssl.domain import load_domain
    from binaural_ssl.lab.sim import tts

    if args.list:
        for name in tts.VOICES:
            info = tts.VOICE_INFO[name]
            state = 'installed' if tts.voice_available(name) else f'missing ({info.package})'
            print(f'{name:22s} {info.engine:9s} {info.gender:6s} {info.split:5s} {state}')
        return 0
    sentences = load_domain(args.domain)
    if args.split != 'all':
        train, held_out = tts.sentence_split(sentences)
        sentences = train if args.split == 'train' else held_out
    if args.limit is not None:
        if args.limit < 1:
            raise ParameterError(f'--limit must be at least 1, got {args.limit}')
        sentences = sentences[:args.limit]
    if args.voices:
        voices = [tts.validate_voice(v).name for v in args.voices]
    else:
        voices = list(tts.VOICES if args.split == 'all' else
                      tts.TRAIN_VOICES if args.split == 'train' else tts.EVAL_VOICES)
    missing = [v for v in voices if not tts.voice_available(v)]
    if missing:
        packages = sorted({tts.VOICE_INFO[v].package for v in missing})
        raise tts.TTSUnavailableError(
            f'voice(s) {", ".join(missing)} not installed (Debian: {" ".join(packages)}); '
            f'choose others with --voices')
    total = len(sentences) * len(voices)
    done = cached = 0
    audio_s = 0.0
    started = time.monotonic()
    for sentence in sentences:
        for voice in voices:
            hit = tts.cache_path(sentence, voice=voice, cache_dir=args.cache_dir).is_file()
            mono, rate = tts.synthesize(sentence, voice=voice, cache_dir=args.cache_dir)
            done += 1
            cached += hit
            audio_s += mono.size / rate
            print(f'[{done:5d}/{total}] {voice}: {sentence}' + (' (cached)' if hit else ''),
                  file=sys.stderr, flush=True)
    root = tts.cache_path('a', voice=voices[0], cache_dir=args.cache_dir).parents[1]
    print(f'{done} utterances ({done - cached} synthesized, {cached} cached), '
          f'{audio_s / 60:.1f} min of speech, in {time.monotonic() - started:.1f} s; '
          f'cache: {root}')
    return 0
