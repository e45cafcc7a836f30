"""
``binaural-ssl simulate``: render binaural audio with its ground truth.

- one utterance at one azimuth: ``simulate (--text TEXT [--voice V] | --wav FILE)
  [--azimuth-deg A] [--rt60-s T] [--ego-noise-db-spl L] [--speech-db-spl L]
  [--sample-rate-hz R] -o OUT.wav``
- a scene: ``simulate --scene SCENE.yaml -o OUT.wav`` (format: ``binaural_ssl.lab.sim.scene``)

Writes a 16-bit stereo wav (channel 0 = left ear) and, next to it (or at ``--truth``), a JSON
ground truth: segments (start/end time, text, voice, world azimuth) and a timeline of the
talker's world and head-relative azimuth and the head yaw every 0.1 s.
"""

import argparse
import json
from pathlib import Path

from binaural_ssl.errors import AudioFormatError, ParameterError

LEAD_S = 0.25
TAIL_S = 0.5


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the options of ``simulate``."""
    source = parser.add_argument_group('one utterance')
    source.add_argument('--text', help='sentence to synthesize (or the transcript of --wav)')
    source.add_argument('--wav', help='mono (or stereo, mixed down) recording to play')
    source.add_argument('--voice', default=None,
                        help='TTS voice (default flite_kal; see binaural-ssl synthesize --list)')
    source.add_argument('--azimuth-deg', type=float, default=None,
                        help='head-relative azimuth, REP 103 (+90 = left ear; default 0)')
    source.add_argument('--rt60-s', type=float, default=None,
                        help='reverberation time; 0 = free field (default 0.3)')
    source.add_argument('--ego-noise-db-spl', type=float, default=None,
                        help='fan ego noise at the ears (default: none)')
    source.add_argument('--speech-db-spl', type=float, default=None,
                        help='speech level at the head position (default 60)')
    source.add_argument('--sample-rate-hz', type=int, default=None,
                        help='output rate (default 16000)')
    source.add_argument('--distance-m', type=float, default=None,
                        help='source distance (default 1.6)')
    source.add_argument('--head', default=None,
                        help="'kemar' (default), a folder of wavs or a .sofa file")
    source.add_argument('--seed', type=int, default=None, help='random seed (default 0)')
    parser.add_argument('--scene', help='scene YAML instead of one utterance')
    parser.add_argument('-o', '--output', required=True, help='stereo wav to write')
    parser.add_argument('--truth', help='ground-truth JSON (default: OUTPUT with .json)')


_SINGLE_OPTIONS = ('text', 'wav', 'voice', 'azimuth_deg', 'rt60_s', 'ego_noise_db_spl',
                   'speech_db_spl', 'sample_rate_hz', 'distance_m', 'head', 'seed')


def single_scene(args: argparse.Namespace) -> dict:
    """Return the scene dict of one utterance at one azimuth (head yaw 0)."""
    if args.text is None and args.wav is None:
        raise ParameterError('give --text (with --voice), --wav, or --scene')
    if args.wav is not None and args.voice is not None:
        raise ParameterError('--voice applies to --text only, not to --wav')
    rt60 = 0.3 if args.rt60_s is None else args.rt60_s
    if rt60 != 0 and not 0.1 <= rt60 <= 2.0:
        raise ParameterError(f'--rt60-s must be 0 (free field) or between 0.1 and 2.0 s, '
                             f'got {rt60:g}')
    utterance = {'start_s': LEAD_S,
                 'azimuth_deg': 0.0 if args.azimuth_deg is None else args.azimuth_deg}
    if args.wav is not None:
        path = Path(args.wav)
        if not path.is_file():
            raise AudioFormatError(f'{path}: no such file')
        utterance['wav'] = str(path.resolve())
        if args.text is not None:
            utterance['text'] = args.text
    else:
        from binaural_ssl.lab.sim.tts import validate_voice

        utterance['text'] = args.text
        utterance['voice'] = validate_voice(args.voice or 'flite_kal').name
    scene = {'name': 'simulate', 'utterances': [utterance], 'head_yaw_deg': 0.0,
             'tail_s': TAIL_S, 'room': {'rt60_s': rt60} if rt60 else None}
    for key, value in (('sample_rate_hz', args.sample_rate_hz), ('seed', args.seed),
                       ('ego_noise_db_spl', args.ego_noise_db_spl),
                       ('speech_db_spl', args.speech_db_spl), ('distance_m', args.distance_m),
                       ('head', args.head)):
        if value is not None:
            scene[key] = value
    return scene


def run(args: argparse.Namespace) -> int:
    """Render, check for clipping, write the wav and the ground truth."""
    from binaural_ssl.audio import write_wav
    from binaural_ssl.lab.sim.scene import load_scene, render_scene

    output = Path(args.output)
    if output.suffix.lower() != '.wav':
        raise ParameterError(f'-o must name a .wav file, got {output}')
    if not output.parent.is_dir():
        raise ParameterError(f'{output.parent}: no such folder for the output')
    truth_path = Path(args.truth) if args.truth else output.with_suffix('.json')
    if args.scene is not None:
        given = [f'--{name.replace("_", "-")}' for name in _SINGLE_OPTIONS
                 if getattr(args, name) is not None]
        if given:
            raise ParameterError(f'{", ".join(given)} cannot be combined with --scene '
                                 f'(set them in the scene file)')
        scene = load_scene(args.scene)
    else:
        scene = load_scene(single_scene(args))
    rendered = render_scene(scene)
    peak = float(abs(rendered.audio).max())
    if peak >= 1.0:
        raise AudioFormatError(
            f'the rendered audio would clip (peak {peak:.2f} of full scale); lower the speech '
            f'or ego-noise level')
    write_wav(output, rendered.audio, rendered.sample_rate_hz)
    truth = rendered.ground_truth()
    truth['audio'] = output.name
    truth_path.write_text(json.dumps(truth, indent=1) + '\n', encoding='utf-8')
    print(f'wrote {output} ({rendered.duration_s:.2f} s, {rendered.sample_rate_hz} Hz, '
          f'{len(rendered.segments)} utterance(s)) and {truth_path}')
    return 0
