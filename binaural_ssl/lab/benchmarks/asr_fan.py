"""
Speech in strong ego noise: ``binaural-ssl benchmark asr --condition fan``.

The eval voices speak held-out domain sentences (``tts.sentence_split``) and out-of-domain
sentences from 45-60 deg off the nose (either side, drawn per rendering) in a room (RT60
``--rt60``, KEMAR head, 1.6 m). The fan's level is set per rendering so that the speech's
active level over the fan's level at the ear facing the talker is the condition's SNR (dB,
broadband). Each rendering is cut by the utterance detector and recognized by the package's
default chain once per ear policy (``--policies``: louder, mix, beam, ...). Printed per
condition and policy: SER (rejections count as errors), accepted right, accepted wrong and
FAR, with 95 % bootstrap intervals over renderings, and the chain's real-time factor (CPU s on
one core per s of audio, front end to decision).
"""

from dataclasses import replace
import json
import math
import multiprocessing
from pathlib import Path
import time

from binaural_ssl.config_files import config_file
from binaural_ssl.domain import load_domain, parse_domain
from binaural_ssl.errors import ParameterError
from binaural_ssl.lab import stats
from binaural_ssl.lab.sim.room import RoomConfig
from binaural_ssl.ranges import Range
from binaural_ssl.speech import POLICIES as EAR_POLICIES
from binaural_ssl.speech.calibration import CALIBRATION
import numpy as np

SNR_DB = (20.0, 10.0, 5.0, 0.0)
POLICIES = ('louder', 'mix', 'beam')
AZIMUTH_RANGE_DEG = (45.0, 60.0)
PAD_S = 0.5
RATE_HZ = 16000
RECORD = -1e6
CALIBRATION_FAR = 1.0
"""The calibration's FAR limit (%) on the train voices: 1 %, so that new voices stay under 5 %."""
SNR_RANGE = Range(-20.0, 60.0, 'dB', 'speech over fan at the ear facing the talker')


def render_at_snr(mono16: np.ndarray, *, azimuth_deg: float, rt60_s: float, snr_db: float,
                  rng: np.random.Generator) -> np.ndarray:
    """Return ``(n, 2)`` float32: the talker in the room plus the fan at ``snr_db``."""
    from binaural_ssl.lab.sim.render import render_source

    pad = np.zeros(int(PAD_S * RATE_HZ), np.float32)
    speech = render_source(np.concatenate([pad, mono16, pad]), source_rate_hz=RATE_HZ,
                           azimuth_deg=azimuth_deg, room=RoomConfig(rt60_s=rt60_s),
                           speech_db_spl=60.0, rng=rng)
    return add_fan(speech, azimuth_deg=azimuth_deg, snr_db=snr_db, rng=rng)


def add_fan(speech: np.ndarray, *, azimuth_deg: float, snr_db: float,
            rng: np.random.Generator) -> np.ndarray:
    """
    Return ``speech (n, 2)`` plus the head's fan, as float32, at ``snr_db``.

    The SNR is the speech's active level over the fan's level at the ear facing the talker
    (left for azimuth > 0).
    """
    from binaural_ssl.lab.sim.levels import active_rms, rms
    from binaural_ssl.lab.sim.noise import fan_noise

    speech = np.asarray(speech, np.float64)
    fan = fan_noise(speech.shape[0], sample_rate_hz=RATE_HZ, level_db_spl=60.0,
                    rng=rng).astype(np.float64)
    ear = 0 if azimuth_deg > 0 else 1
    gain = active_rms(speech[:, ear], sample_rate_hz=RATE_HZ) / rms(fan[:, ear])
    return (speech + fan * gain * 10.0 ** (-snr_db / 20.0)).astype(np.float32)


def material(*, split: str, n_sentences: int | None, n_ood: int | None, voices,
             seed: int) -> list[tuple]:
    """
    Return ``(text, voice, in_domain, mono16)`` items of ``split`` (``eval`` or ``train``).

    In-domain: the held-out domain sentences (eval) or the others (train,
    ``tts.sentence_split``); out of domain: the even (eval) or odd (train) lines of
    ``config/out_of_domain.txt``. ``n_sentences`` / ``n_ood`` of them (None: all) are drawn
    with ``seed``; each is spoken by every voice.
    """
    from binaural_ssl.audio import resample
    from binaural_ssl.lab.sim import tts

    rng = np.random.default_rng(seed)
    train, held_out = tts.sentence_split(load_domain())
    ood = parse_domain(config_file('out_of_domain.txt').read_text(encoding='utf-8'),
                       source='config/out_of_domain.txt')
    ood = ood[0::2] if split == 'eval' else ood[1::2]
    domain = held_out if split == 'eval' else train
    items = []
    for sentences, in_domain, count in ((domain, True, n_sentences), (ood, False, n_ood)):
        chosen = [sentences[i] for i in sorted(rng.permutation(len(sentences))[:count])]
        for text, voice, mono, rate in tts.corpus_audio(chosen, voices, skip_missing=True):
            mono16 = resample(np.asarray(mono, np.float32), from_rate_hz=rate,
                              to_rate_hz=RATE_HZ)
            items.append((text, voice, in_domain, mono16 / max(float(np.abs(mono16).max()),
                                                               1e-9) * 0.3))
    return items


_STATE: dict = {}


def _init_worker(policies: tuple[str, ...]) -> None:
    from binaural_ssl.speech.engines import general_engine
    from binaural_ssl.speech.pipeline import SpeechPipeline

    engine = general_engine('whisper')
    domain = load_domain()
    base = SpeechPipeline(domain, engine=engine).config
    # Every rescoring is accepted here (RECORD): the thresholds are applied afterwards
    # (``decide``), and the rescoring runs whatever its threshold, so the CPU time is the
    # default chain's.
    _STATE['pipelines'] = {policy: SpeechPipeline(domain, replace(
        base, channel=policy, rescore_min_margin=RECORD), engine=engine) for policy in policies}


def _run_job(job: tuple) -> list[dict]:
    """Render one item in one condition and recognize it with every policy."""
    from binaural_ssl.speech.detector import detect_utterances

    (text, voice, in_domain, mono16), (snr_db, rt60_s), seed = job
    rng = np.random.default_rng(seed)
    azimuth = float(rng.uniform(*AZIMUTH_RANGE_DEG)) * (1 if rng.random() < 0.5 else -1)
    binaural = render_at_snr(mono16, azimuth_deg=azimuth, rt60_s=rt60_s, snr_db=snr_db,
                             rng=rng)
    utterances = detect_utterances(binaural, sample_rate_hz=RATE_HZ)
    rows = []
    for policy, pipeline in _STATE['pipelines'].items():
        row = {'text': text, 'voice': voice, 'in_domain': in_domain, 'snr_db': snr_db,
               'rt60_s': rt60_s, 'azimuth_deg': round(azimuth, 2), 'policy': policy,
               'seed': seed, 'detected': bool(utterances), 'result': None, 'cpu_s': 0.0,
               'audio_s': 0.0}
        if utterances:
            start = int(round(utterances[0].start_s * RATE_HZ))
            end = int(round(utterances[-1].end_s * RATE_HZ))
            cpu = time.process_time()
            result = pipeline.recognize(binaural[start:end], start_s=utterances[0].start_s,
                                        end_s=utterances[-1].end_s,
                                        noise_floor=utterances[0].noise_floor)
            row.update(result=result.to_dict(), cpu_s=time.process_time() - cpu,
                       audio_s=(end - start) / RATE_HZ)
        rows.append(row)
    return rows


def run(items: list[tuple], conditions: list[tuple[float, float]], policies: tuple[str, ...],
        *, seed: int, jobs: int = 1) -> list[dict]:
    """Return one row per item, condition and policy (``_run_job``)."""
    work = [(item, condition, seed + 1000 * c + k)
            for c, condition in enumerate(conditions) for k, item in enumerate(items)]
    if jobs <= 1:
        _init_worker(policies)
        nested = [_run_job(job) for job in work]
    else:
        with multiprocessing.get_context('fork').Pool(jobs, initializer=_init_worker,
                                                      initargs=(policies,)) as pool:
            nested = pool.map(_run_job, work, chunksize=1)
    return [row for rows in nested for row in rows]


def said(row: dict, min_margin: float | None) -> str | None:
    """
    Return the sentence the chain says for a recorded row, with ``min_margin`` applied.

    ``None`` = no rescoring (DOCKS alone). A rescored sentence is said when its margin reaches
    ``min_margin``; else DOCKS's sentence when DOCKS had accepted it, else nothing.
    """
    result = row['result']
    if result is None:
        return None
    rescored = result.get('rescored')
    if rescored is None:
        return result['sentence']
    if min_margin is not None and rescored['margin'] >= min_margin:
        return rescored['sentence']
    return result['docks_candidate'] if rescored['docks_accepted'] else None


def outcome(row: dict, min_margin: float | None) -> str:
    """Return ``right``, ``wrong`` (accepted, another sentence) or ``rejected``."""
    sentence = said(row, min_margin)
    if sentence is None:
        return 'rejected'
    return 'right' if sentence == row['text'] else 'wrong'


def calibrate_margin(rows: list[dict], *, max_far: float = CALIBRATION_FAR) -> float:
    """
    Return the rescoring margin with the most in-domain sentences right at FAR <= ``max_far``.

    Over every recorded margin of ``rows`` (pooled over conditions and policies); ties go to
    the larger (safer) margin.
    """
    margins = sorted({r['result']['rescored']['margin'] for r in rows
                      if r['result'] and r['result'].get('rescored')})
    best, best_right = math.inf, -1
    n_ood = max(sum(not r['in_domain'] for r in rows), 1)
    for margin in margins + [math.inf]:
        outcomes = [(r['in_domain'], outcome(r, margin)) for r in rows]
        far = 100.0 * sum(not i and o != 'rejected' for i, o in outcomes) / n_ood
        right = sum(i and o == 'right' for i, o in outcomes)
        if far <= max_far and right >= best_right:
            best, best_right = margin, right
    return best


def summarize(rows: list[dict], rng: np.random.Generator, min_margin: float | None) -> dict:
    """
    Return the figures of one condition and policy, each ``(value, low, high)`` in %.

    ``min_margin``: the rescoring's threshold (``said``).
    ``ser`` over in-domain renderings (rejections count), ``right`` / ``wrong`` accepted
    right / wrong of in-domain, ``far`` accepted out-of-domain; ``rtf`` the chain's CPU over
    the audio it heard.
    """
    ind = [outcome(r, min_margin) for r in rows if r['in_domain']]
    ood = [outcome(r, min_margin) for r in rows if not r['in_domain']]

    def share(outcomes, wanted):
        values = [100.0 * (o in wanted) for o in outcomes]
        return stats.estimate_interval(values, rng) if values else (np.nan,) * 3

    audio = sum(r['audio_s'] for r in rows)
    return {'n_in': len(ind), 'n_ood': len(ood),
            'ser': share(ind, ('wrong', 'rejected')), 'right': share(ind, ('right',)),
            'wrong': share(ind, ('wrong',)), 'far': share(ood, ('right', 'wrong')),
            'rtf': sum(r['cpu_s'] for r in rows) / audio if audio else np.nan}


def _fmt(figure: tuple) -> str:
    value, low, high = figure
    return f'{value:5.1f} [{low:4.1f}-{high:5.1f}]'


def print_table(rows: list[dict], systems: dict[str, float | None], *, seed: int) -> None:
    """Print one line per condition, policy and system (label -> rescoring margin)."""
    rng = np.random.default_rng(seed)
    print(f'{"SNR dB":>6} {"RT60":>4} {"policy":<7} {"system":<16} {"SER %":<18} '
          f'{"accepted right %":<18} {"accepted wrong %":<18} {"FAR %":<18} {"RTF":>5}')
    conditions = list(dict.fromkeys((r['snr_db'], r['rt60_s']) for r in rows))
    policies = list(dict.fromkeys(r['policy'] for r in rows))
    for snr_db, rt60_s in conditions:
        for policy in policies:
            cell = [r for r in rows
                    if (r['snr_db'], r['rt60_s'], r['policy']) == (snr_db, rt60_s, policy)]
            for label, margin in systems.items():
                s = summarize(cell, rng, margin)
                print(f'{snr_db:6g} {rt60_s:4g} {policy:<7} {label:<16} {_fmt(s["ser"]):<18} '
                      f'{_fmt(s["right"]):<18} {_fmt(s["wrong"]):<18} {_fmt(s["far"]):<18} '
                      f'{s["rtf"]:5.3f}', flush=True)
    cells = max(len(conditions) * len(policies), 1)
    n_in = sum(r['in_domain'] for r in rows) // cells
    print(f'# per cell: {n_in} in-domain and {len(rows) // cells - n_in} out-of-domain '
          'renderings; [95 % bootstrap interval over renderings]; RTF: CPU s per s of audio, '
          'front end to decision (rescoring included)')


def fan_main(args) -> int:
    """Run ``--condition fan`` (``asr_table``'s parser); return 0."""
    from binaural_ssl.lab.sim import tts

    full = bool(args.full)
    voices = args.eval_voices.split(',') if args.eval_voices else list(tts.EVAL_VOICES)
    snrs = args.snr or list(SNR_DB)
    rt60s = args.rt60 or [0.6]
    policies = tuple(args.policies or POLICIES)
    unknown = [p for p in policies if p not in EAR_POLICIES or p == 'ssl']
    if unknown:
        raise ParameterError(f'--policies: unknown or azimuth-bound policy {unknown[0]!r} '
                             f'(one of {", ".join(p for p in EAR_POLICIES if p != "ssl")})')
    for snr in snrs:
        SNR_RANGE.check('--snr', snr)
    for rt60 in rt60s:
        RoomConfig(rt60_s=rt60)
    n_sentences = args.sentences or (None if full else 12)
    n_ood = args.ood or (None if full else 6)
    conditions = [(float(snr), float(rt60)) for rt60 in rt60s for snr in snrs]
    calib_voices = (args.calib_voices.split(',') if args.calib_voices else list(tts.TRAIN_VOICES))
    evaluation = material(split='eval', n_sentences=n_sentences, n_ood=n_ood, voices=voices,
                          seed=args.seed)
    calibration = material(split='train', n_sentences=n_sentences, n_ood=n_ood,
                           voices=calib_voices, seed=args.seed + 1)
    print(f'# binaural-ssl benchmark asr --condition fan: {len(evaluation)} eval utterances '
          f'({", ".join(voices)}), {len(calibration)} calibration utterances '
          f'({", ".join(calib_voices)}) x {len(conditions)} conditions x policies '
          f'{", ".join(policies)}; talker {AZIMUTH_RANGE_DEG[0]:g}-{AZIMUTH_RANGE_DEG[1]:g} deg '
          'off the nose, KEMAR in a room, SNR at the ear facing the talker', flush=True)
    t0 = time.time()
    calib_rows = run(calibration, conditions, policies, seed=args.seed + 50000, jobs=args.jobs)
    rows = run(evaluation, conditions, policies, seed=args.seed, jobs=args.jobs)
    tuned = calibrate_margin(calib_rows)
    shipped = CALIBRATION['whisper'].rescore_min_margin
    print(f'# rescoring margin: shipped {shipped:g}; calibrated on the calibration voices '
          f'(most right at FAR <= {CALIBRATION_FAR:g} %, all conditions and policies pooled) '
          f'{tuned:g}')
    print_table(rows, {'DOCKS': None, f'rescored {shipped:g}': shipped,
                       f'rescored {tuned:g}': tuned}, seed=args.seed)
    print(f'wall time {time.time() - t0:.0f} s')
    if args.json:
        Path(args.json).write_text(json.dumps({'eval': rows, 'calibration': calib_rows},
                                              indent=1), encoding='utf-8')
    return 0
