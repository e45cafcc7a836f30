"""
Print the simulator's figures: cues, RT60, levels and rendering speed.

Usage: ``python -m binaural_ssl.lab.sim.benchmark``. A benchmark is a script that prints what it
measured (STYLE.md 5.4), not a timed test: speeds depend on the machine and its load.
"""

import sys
import time

from binaural_ssl.lab.sim.head import load_head
from binaural_ssl.lab.sim.levels import active_rms, level_db_spl, rms_to_db_spl
from binaural_ssl.lab.sim.render import render_source, white_noise_burst
from binaural_ssl.lab.sim.room import binaural_room_ir, measure_rt60_s, RoomConfig
from binaural_ssl.lab.sim.streaming import StreamingRenderer
from binaural_ssl.lab.sim.tts import load_utterance, shipped_utterances
import numpy as np
import scipy.signal

RATE = 16000


def interaural_cues(audio: np.ndarray, sample_rate_hz: int) -> tuple[float, float]:
    """Return (ITD in ms from the 0-1.5 kHz cross-correlation, broadband ILD in dB), L - R."""
    sos = scipy.signal.butter(4, 1500.0, fs=sample_rate_hz, output='sos')
    left = scipy.signal.sosfilt(sos, audio[:, 0].astype(np.float64))
    right = scipy.signal.sosfilt(sos, audio[:, 1].astype(np.float64))
    corr = scipy.signal.correlate(right, left, mode='full', method='fft')
    i = int(np.argmax(corr))
    y0, y1, y2 = corr[i - 1], corr[i], corr[i + 1]
    lag = i - (left.size - 1) + 0.5 * (y0 - y2) / (y0 - 2.0 * y1 + y2)
    ild = 10.0 * np.log10(np.sum(audio[:, 0] ** 2.0) / np.sum(audio[:, 1] ** 2.0))
    return 1000.0 * lag / sample_rate_hz, float(ild)


def main() -> int:
    """Measure and print."""
    head = load_head('kemar')
    rng = np.random.default_rng(0)
    burst = white_noise_burst(1.0, sample_rate_hz=RATE, rng=rng)
    print(f'head {head!r}: interaural_distance_m {head.interaural_distance_m:.3f}')
    print('ITD/ILD of white noise, free field, 16 kHz (positive = left ear leads/louder):')
    for azimuth in (0, 30, -30, 60, -60, 90, -90):
        itd, ild = interaural_cues(render_source(burst, source_rate_hz=RATE,
                                                 azimuth_deg=azimuth, rng=rng), RATE)
        print(f'  azimuth {azimuth:+4d} deg: ITD {itd:+.3f} ms  ILD {ild:+5.1f} dB')

    print('RT60 requested vs measured (Schroeder, T20) on the rendered BRIR:')
    for rt60 in (0.25, 0.3, 0.4, 0.5, 0.8):
        measured = [measure_rt60_s(binaural_room_ir(head, azimuth_deg=a,
                                                    room=RoomConfig(rt60_s=rt60),
                                                    sample_rate_hz=RATE,
                                                    rng=np.random.default_rng(1)),
                                   sample_rate_hz=RATE) for a in (0, 45, -90)]
        print(f'  {rt60:.2f} s -> ' + ', '.join(f'{m:.3f}' for m in measured)
              + f' s (az 0/45/-90; worst {max(abs(m / rt60 - 1) for m in measured):.1%})')

    print('levels at the ears (mean over 12 directions, both ears):')
    utterance = shipped_utterances()[0]
    mono, rate = load_utterance(utterance)
    for room in (None, RoomConfig(rt60_s=0.3)):
        for level in (60.0, 80.0):
            powers = [active_rms(render_source(mono, source_rate_hz=rate, azimuth_deg=a,
                                               room=room, speech_db_spl=level,
                                               rng=np.random.default_rng(2)),
                                 sample_rate_hz=RATE) ** 2 for a in range(-180, 180, 30)]
            print(f'  speech ({utterance.voice}) {level:.0f} dB SPL, '
                  f'{"free field" if room is None else "RT60 0.3 s"}: active level '
                  f'{rms_to_db_spl(np.sqrt(np.mean(powers))):.1f} dB SPL')
    clean = render_source(mono, source_rate_hz=rate, azimuth_deg=30, speech_db_spl=80,
                          rng=np.random.default_rng(3))
    noisy = render_source(mono, source_rate_hz=rate, azimuth_deg=30, speech_db_spl=80,
                          ego_noise_db_spl=60, rng=np.random.default_rng(3))
    noise = noisy - clean
    print(f'  fan ego noise 60 dB SPL: {level_db_spl(noise):.2f} dB SPL (L '
          f'{level_db_spl(noise[:, 0]):.2f}, R {level_db_spl(noise[:, 1]):.2f})')

    print('rendering speed (real-time factor = compute time / audio time):')
    for azimuth in np.arange(-180.0, 180.0, 1.0):     # warm the HRIR cache first
        head.hrir(float(azimuth), sample_rate_hz=RATE)
    long_mono = np.tile(mono, 8)
    duration = long_mono.size / rate
    for room in (None, RoomConfig(rt60_s=0.3), RoomConfig(rt60_s=0.5)):
        started = time.perf_counter()
        render_source(long_mono, source_rate_hz=rate, azimuth_deg=30, room=room,
                      ego_noise_db_spl=60, rng=np.random.default_rng(4))
        elapsed = time.perf_counter() - started
        name = 'free field' if room is None else f'RT60 {room.rt60_s} s'
        print(f'  render_source, {name}, {duration:.1f} s: RTF {elapsed / duration:.4f}')
    for room in (None, RoomConfig(rt60_s=0.3)):
        for block, turn in ((1024, 0.0), (1024, 60.0), (256, 60.0)):
            renderer = StreamingRenderer(head, sample_rate_hz=RATE, room=room,
                                         ego_noise_db_spl=60, rng=np.random.default_rng(5))
            started = time.perf_counter()
            renderer.play(long_mono, source_rate_hz=rate, world_azimuth_deg=40.0)
            yaw, frames = -30.0, 0
            while renderer.busy:
                renderer.render(block, head_yaw_deg=yaw)
                yaw += turn * block / RATE
                frames += block
            elapsed = time.perf_counter() - started
            name = 'free field' if room is None else f'RT60 {room.rt60_s} s'
            print(f'  StreamingRenderer, {name}, block {block}, head turning {turn:.0f} '
                  f'deg/s: RTF {elapsed / (frames / RATE):.4f}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
