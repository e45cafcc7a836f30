"""
Make a head's ear gain table for the ``snr`` listening policy (``control.listening``).

For each head-relative azimuth (every ``step_deg`` over the full circle) a steady
speech-shaped noise is rendered through the head in the free field; the left ear's band
powers over the speech bands of ``benchmarks.ear_snr`` (SII one-third octaves, 200-5000 Hz),
in dB and weighted by the SII's band importance, are the ear's gain for that azimuth. The
table is centred on its mean (the policy uses differences only) and written as JSON:

    python -m binaural_ssl.lab.ear_gain --head kemar --out binaural_ssl/data/ear_gain/kemar.json

The shipped KEMAR table is made so; ``test/lab/test_lab_ear_gain.py`` checks that this code
reproduces it.
"""

import argparse
import json
from pathlib import Path

from binaural_ssl.lab.benchmarks.ear_snr import BAND_IMPORTANCE, band_powers, RATE_HZ, render_at
import numpy as np

STEP_DEG = 5.0
NOISE_S = 2.0
SEED = 29


def ear_gain_table(head_name: str = 'kemar', *, step_deg: float = STEP_DEG,
                   noise_s: float = NOISE_S, seed: int = SEED) -> dict:
    """Return the JSON-ready table ``{head, azimuths_deg, left_db, method}`` of a head."""
    from binaural_ssl.lab.sim import tts
    from binaural_ssl.lab.sim.head import load_head
    from binaural_ssl.lab.sim.noise import speech_shaped_noise

    head = load_head(head_name)
    speech = np.concatenate([tts.load_utterance(u)[0] for u in tts.shipped_utterances()[:6]])
    noise = speech_shaped_noise(int(noise_s * RATE_HZ), reference=speech,
                                sample_rate_hz=RATE_HZ, rng=np.random.default_rng(seed))
    azimuths = np.arange(-180.0, 180.0 + 0.5 * step_deg, step_deg)
    left_db = []
    for azimuth in azimuths:
        ears = render_at(noise, head=head, room=None, world_deg=float(azimuth), yaw_deg=0.0,
                         distance_m=1.6, db_spl=60.0, seed=seed)
        left_db.append(float(10.0 * np.log10(band_powers(ears)[0]) @ BAND_IMPORTANCE))
    left_db = np.asarray(left_db) - np.mean(left_db)
    return {'head': head_name, 'azimuths_deg': azimuths.round(3).tolist(),
            'left_db': left_db.round(3).tolist(),
            'method': 'binaural_ssl.lab.ear_gain: free field, speech-shaped noise, SII '
                      'band-importance weighted left-ear band levels (dB), mean removed'}


def main(argv: list[str] | None = None) -> int:
    """Write a head's table (``--out``), or print it."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--head', default='kemar', help='head (sim.head.load_head name)')
    parser.add_argument('--step-deg', type=float, default=STEP_DEG)
    parser.add_argument('--out', type=Path, help='JSON file to write (default: print)')
    args = parser.parse_args(argv)
    text = json.dumps(ear_gain_table(args.head, step_deg=args.step_deg), indent=1) + '\n'
    if args.out is None:
        print(text, end='')
    else:
        args.out.write_text(text)
        print(f'wrote {args.out}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
