"""
Make the shipped utterances in ``binaural_ssl/data/utterances/`` (run once, output committed).

Usage: ``python -m binaural_ssl.lab.sim.make_shipped_utterances``. Needs flite and festival with
the kal_diphone and us-slt-hts voices. Writes 36 short 16 kHz mono flac files (6 sentences
for each of 6 voices) and ``manifest.json``. Training voices read training sentences and the
held-out voices read held-out sentences (``tts.sentence_split``), so an evaluation on the
``eval`` part uses neither voices nor sentences seen in training.
"""

import json
import sys

from binaural_ssl.audio import resample
from binaural_ssl.domain import load_domain
from binaural_ssl.lab.sim.tts import (_write_flac, MANIFEST_NAME, sentence_split, synthesize,
                                      UTTERANCES_DIR, VOICE_INFO)
import numpy as np

SHIPPED_VOICES = ('flite_kal', 'flite_awb', 'flite_slt', 'festival_kal_diphone',
                  'flite_rms', 'festival_slt_hts')
PER_VOICE = 6
RATE_HZ = 16000


def choose_sentences(pool: list[str], count: int, offset: int) -> list[str]:
    """Pick ``count`` sentences spread evenly over ``pool``, shifted by ``offset``."""
    step = len(pool) / count
    return [pool[(int(i * step) + offset) % len(pool)] for i in range(count)]


def main() -> int:
    """Synthesize the shipped set and write its manifest."""
    train, held_out = sentence_split(load_domain())
    UTTERANCES_DIR.mkdir(parents=True, exist_ok=True)
    for old in UTTERANCES_DIR.glob('*.flac'):
        old.unlink()
    entries = []
    offsets = {'train': 0, 'eval': 0}
    for voice in SHIPPED_VOICES:
        split = VOICE_INFO[voice].split
        pool = train if split == 'train' else held_out
        for number, text in enumerate(choose_sentences(pool, PER_VOICE, offsets[split])):
            mono, rate = synthesize(text, voice=voice)
            mono = resample(mono, from_rate_hz=rate, to_rate_hz=RATE_HZ)
            mono = (mono * (0.5 / np.max(np.abs(mono)))).astype(np.float32)
            name = f'{voice}_{number:02d}.flac'
            _write_flac(UTTERANCES_DIR / name, mono, RATE_HZ)
            entries.append({'file': name, 'text': text, 'voice': voice, 'split': split,
                            'duration_s': round(mono.size / RATE_HZ, 3)})
        offsets[split] += 3
    manifest = {
        'description': 'Pre-synthesized domain sentences (16 kHz mono flac, peak 0.5), made by '
                       'binaural_ssl/sim/make_shipped_utterances.py',
        'sample_rate_hz': RATE_HZ,
        'voices': {v: {'engine': VOICE_INFO[v].engine, 'engine_voice': VOICE_INFO[v].engine_voice,
                       'gender': VOICE_INFO[v].gender, 'split': VOICE_INFO[v].split}
                   for v in SHIPPED_VOICES},
        'sentence_split': 'every 5th domain sentence (index 0, 5, ...) is held out (eval)',
        'utterances': entries,
    }
    text = json.dumps(manifest, indent=1) + '\n'
    (UTTERANCES_DIR / MANIFEST_NAME).write_text(text, encoding='utf-8')
    total = sum(p.stat().st_size for p in UTTERANCES_DIR.iterdir())
    print(f'wrote {len(entries)} utterances, {total / 1e6:.2f} MB, to {UTTERANCES_DIR}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
