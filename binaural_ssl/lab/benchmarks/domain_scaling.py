"""
How recognition scales with the domain: ``binaural-ssl benchmark domain [--sizes ...]``.

For each size a domain of that many distinct sentences is made from the default domain's
words (the default domain's own sentences first), written to a file and recognized by
``binaural-ssl recognize``'s code path (``iter_recognize_file``, default engine and decision)
on one shipped utterance, in a fresh process per size. Printed per size: the time to load the
domain and build the pipeline, the time of the utterance, the peak resident memory of the
process and the sentence recognized.
"""

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time

from binaural_ssl.lab.benchmarks import one_line_errors
import numpy as np

SIZES = (185, 1000, 10000, 100000)
UTTERANCE = ('flite_slt', 'pick up the green cup')
MODULE = 'binaural_ssl.lab.benchmarks.domain_scaling'


def make_domain(size: int, *, seed: int = 2018) -> list[str]:
    """Return ``size`` distinct sentences: the default domain's, then random ones of its words."""
    from binaural_ssl.domain import load_domain

    base = load_domain()
    words = sorted({w for s in base for w in s.split()})
    rng = np.random.default_rng(seed)
    out, seen = list(base[:size]), set(base[:size])
    while len(out) < size:
        sentence = ' '.join(rng.choice(words, size=int(rng.integers(3, 8))))
        if sentence not in seen:
            seen.add(sentence)
            out.append(sentence)
    return out


def measure_one(size: int) -> dict:
    """In this process: build the pipeline for a domain of ``size``, recognize one utterance."""
    from binaural_ssl.domain import load_domain
    from binaural_ssl.lab.sim.tts import load_utterance, shipped_utterances
    from binaural_ssl.speech.pipeline import recognize_stream, SpeechPipeline

    shipped = {(u.voice, u.text): u for u in shipped_utterances()}
    mono, rate = load_utterance(shipped[UTTERANCE])
    pad = np.zeros(rate // 2, np.float32)
    mono = 0.5 * np.concatenate([pad, mono, pad])
    with tempfile.TemporaryDirectory() as folder:
        path = f'{folder}/domain.txt'
        with open(path, 'w', encoding='utf-8') as out:
            out.write('\n'.join(make_domain(size)) + '\n')
        t0 = time.perf_counter()
        pipeline = SpeechPipeline(load_domain(path), sample_rate_hz=rate)
        built_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    results = list(recognize_stream([np.stack([mono, 0.8 * mono], axis=1)],
                                    sample_rate_hz=rate, pipeline=pipeline))
    utterance_s = time.perf_counter() - t0
    return {'size': size, 'build_s': built_s, 'utterance_s': utterance_s,
            'peak_mb': resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
            'sentence': results[0].sentence if results else None}


@one_line_errors('benchmark domain')
def main(argv: list[str] | None = None) -> int:
    """Print one row per domain size; return 0."""
    parser = argparse.ArgumentParser(prog='binaural-ssl benchmark domain',
                                     description=__doc__.split('\n\n')[0])
    parser.add_argument('--sizes', type=int, nargs='+', default=list(SIZES))
    parser.add_argument('--one', type=int, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.one is not None:
        print(json.dumps(measure_one(args.one)))
        return 0
    print(f'# binaural-ssl benchmark domain: one utterance ({UTTERANCE[1]!r}, {UTTERANCE[0]}), '
          'default engine and decision, a fresh process per size')
    print('| sentences | load + build, s | utterance, s | peak memory, MB | recognized |')
    print('|---|---|---|---|---|')
    for size in args.sizes:
        done = subprocess.run([sys.executable, '-m', MODULE, '--one', str(size)],
                              capture_output=True, text=True, check=False)
        if done.returncode != 0:
            print(f'| {size} | failed: {done.stderr.strip().splitlines()[-1:]} | | | |')
            continue
        row = json.loads(done.stdout.strip().splitlines()[-1])
        print(f'| {size} | {row["build_s"]:.2f} | {row["utterance_s"]:.2f} | '
              f'{row["peak_mb"]:.0f} | {row["sentence"]} |', flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
