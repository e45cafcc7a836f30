"""
Speed of the streaming localizer: ``python -m binaural_ssl.lab.localizer_timing``.

Renders shipped utterances with the simulator, streams them through a ``Localizer`` in
1024-frame chunks on one core (``torch.set_num_threads(1)``) with the activity gate held
open (every window is analysed: the worst case), and prints the CPU real-time factor and the
milliseconds per window with and without the MLP and the tracking filter.
"""

import argparse
from dataclasses import replace
import time

from binaural_ssl.localization.localizer import Localizer, LocalizerConfig
from binaural_ssl.localization.model import load_model, SSLModel
import numpy as np


def measure(model: SSLModel, audio: np.ndarray, *, config: LocalizerConfig,
            repeats: int = 3, chunk_frames: int = 1024) -> tuple[float, float, int]:
    """Return ``(real-time factor, ms per window, windows)``: best CPU time of ``repeats``."""
    localizer = Localizer(model, config=config)
    localizer.process(audio[:model.sample_rate_hz])
    localizer.reset()
    best, windows = float('inf'), 0
    for _ in range(repeats):
        started = time.process_time()
        windows = 0
        for start in range(0, audio.shape[0], chunk_frames):
            windows += len(localizer.process(audio[start:start + chunk_frames]))
        best = min(best, time.process_time() - started)
        localizer.reset()
    duration = audio.shape[0] / model.sample_rate_hz
    return best / duration, 1000.0 * best / max(windows, 1), windows


def main(argv: list[str] | None = None) -> int:
    """Print the timing table."""
    parser = argparse.ArgumentParser(prog='python -m binaural_ssl.lab.localizer_timing')
    parser.add_argument('--model', default=None, help='model file (default: shipped)')
    parser.add_argument('--utterances', type=int, default=8, help='shipped utterances used')
    args = parser.parse_args(argv)

    import torch

    from binaural_ssl.lab.sim import tts
    from binaural_ssl.lab.sim.render import render_source

    torch.set_num_threads(1)
    model = load_model(args.model)
    rate = model.sample_rate_hz
    rng = np.random.default_rng(0)
    clips = []
    for utterance in tts.shipped_utterances()[:args.utterances]:
        mono, src_rate = tts.load_utterance(utterance)
        clips.append(render_source(mono, source_rate_hz=src_rate, azimuth_deg=30.0,
                                   sample_rate_hz=rate, rng=rng))
    audio = np.concatenate(clips)
    base = LocalizerConfig(sample_rate_hz=rate, activity_db=0.0, silence_db=-200.0)
    print(f'{audio.shape[0] / rate:.1f} s of speech at {rate} Hz, window {base.window_s} s, '
          f'hop {base.hop_s} s, one core, gate held open')
    for use_mlp in (True, False):
        for tracking in (False, True):
            rtf, ms, n = measure(model, audio,
                                 config=replace(base, use_mlp=use_mlp, tracking=tracking))
            print(f'  mlp={use_mlp!s:5} tracking={tracking!s:5}: RTF {rtf:.4f}, '
                  f'{ms:.2f} ms per window ({n} windows)')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
