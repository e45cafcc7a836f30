"""
Speech in strong ego noise: ``binaural-ssl benchmark asr --condition fan``.

The eval voices speak held-out domain sentences (``tts.sentence_split``) and out-of-domain
sentences from 45-60 deg off the nose (either side, drawn per rendering) in a room (RT60
``--rt60``, KEMAR head, 1.6 m). The fan's level is set per rendering so that the speech's
active level over the fan's level at the ear facing the talker is the condition's SNR (dB,
broadband). Each rendering is cut by the utterance detector and recognized by the package's
default chain once per ear policy (``--policies``: louder, mix, beam, bands, ...; ``EAR+oa``
is policy ``EAR`` with observation adding, ``OA_SHARE`` of the noisy ear added back to the
denoised one, ``binaural_ssl.speech.enhance``). Printed per condition and policy: SER
(rejections count as errors), accepted right, accepted wrong and FAR, with 95 % bootstrap
intervals over renderings, the word accuracy of Whisper's first hypothesis on the in-domain
renderings (1 - WER), and the chain's real-time factor (CPU s on one core per s of audio,
front end to decision); then each policy's paired differences from the first (the same
renderings, a paired bootstrap). ``--whisper-model DIR`` swaps in another CTranslate2 Whisper
model folder (e.g. a larger one) for the default ``tiny.en``.

``--negatives near-miss`` adds hard negatives made from the domain (``near_miss``: one content
word substituted, deleted or inserted; babble; music) of the train sentences and voices to the
calibration set and of the held-out ones to the evaluation set, and prints instead the
in-domain outcomes (right, wrong, confirm) and each negative class's FAR per SNR, for today's
decision (``before_system``) and with the span test (``span_system``, its threshold calibrated
on the train voices, ``calibrate_span``), with what separates near misses from right
sentences (``print_separation``, ``print_roc``) and the span confidence's fit. ``--records``
decides a recorded run again.
"""

from dataclasses import replace
import json
import math
import multiprocessing
from pathlib import Path
import time

from binaural_ssl.config_files import config_file
from binaural_ssl.domain import load_domain, parse_domain
from binaural_ssl.errors import ModelError, ParameterError
from binaural_ssl.lab import stats
from binaural_ssl.lab.sim.room import RoomConfig
from binaural_ssl.ranges import Range
from binaural_ssl.speech import POLICIES as EAR_POLICIES
from binaural_ssl.speech.calibration import CALIBRATION
import numpy as np

SNR_DB = (20.0, 10.0, 5.0, 0.0)
POLICIES = ('louder', 'mix', 'beam')
OA_SUFFIX = '+oa'
OA_SHARE = 0.5
"""Observation adding of the ``EAR+oa`` policies: the noisy ear's share in what Whisper hears."""
AZIMUTH_RANGE_DEG = (45.0, 60.0)
PAD_S = 0.5
RATE_HZ = 16000
RECORD = -1e6
CALIBRATION_FAR = 1.0
SPAN_CALIBRATION_FARS = (1.0, 5.0)
"""The near-miss FAR limits (%) the span threshold is calibrated at on the train voices."""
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


def item_kind(in_domain: bool) -> str:
    """Return the class of a ``material`` item: ``domain`` or ``unrelated``."""
    return 'domain' if in_domain else 'unrelated'


def negative_material(*, split: str, per_class: int, n_noise: int, voices,
                      seed: int) -> list[tuple]:
    """
    Return the hard negatives of ``split``: ``(text, voice, False, mono16, kind)`` items.

    Near misses (``near_miss.near_misses``, ``per_class`` per class) of the split's domain
    sentences (``tts.sentence_split``: held out for eval), each spoken by every voice; then
    ``n_noise`` babble items (three of the split's out-of-domain sentences by three of its
    voices at once) and ``n_noise`` music-like items (``near_miss.music``), text
    ``'<kind> <k>'``, voice ``'-'``.
    """
    from binaural_ssl.audio import resample
    from binaural_ssl.lab.benchmarks import near_miss
    from binaural_ssl.lab.sim import tts

    rng = np.random.default_rng(seed)
    domain = load_domain()
    train, held_out = tts.sentence_split(domain)
    misses = near_miss.near_misses(held_out if split == 'eval' else train, domain,
                                   per_class=per_class, rng=rng)
    kinds = {text: kind for text, kind, _ in misses}
    items = []

    def mono16_of(mono, rate):
        mono16 = resample(np.asarray(mono, np.float32), from_rate_hz=rate, to_rate_hz=RATE_HZ)
        return mono16 / max(float(np.abs(mono16).max()), 1e-9) * 0.3

    for text, voice, mono, rate in tts.corpus_audio(list(kinds), voices, skip_missing=True):
        items.append((text, voice, False, mono16_of(mono, rate), kinds[text]))
    ood = parse_domain(config_file('out_of_domain.txt').read_text(encoding='utf-8'),
                       source='config/out_of_domain.txt')
    ood = ood[0::2] if split == 'eval' else ood[1::2]
    voices = list(voices)
    for k in range(n_noise):
        talkers = [mono16_of(*tts.find_audio(ood[int(i)], voice=voices[j % len(voices)]))
                   for j, i in enumerate(rng.permutation(len(ood))[:3])]
        items.append((f'babble {k}', '-', False, near_miss.babble(talkers, rng=rng), 'babble'))
        items.append((f'music {k}', '-', False,
                      near_miss.music(float(rng.uniform(1.5, 2.5)), sample_rate_hz=RATE_HZ,
                                      rng=rng), 'music'))
    return items


def ear_policy(policy: str) -> tuple[str, bool]:
    """Return ``(ear policy, observation adding)`` of a policy name: ``EAR`` or ``EAR+oa``."""
    if policy.endswith(OA_SUFFIX):
        return policy[:-len(OA_SUFFIX)], True
    return policy, False


def policy_config(base, policy: str):
    """Return the ``SpeechConfig`` of a benchmark policy from the default one ``base``."""
    from binaural_ssl.speech.enhance import DenoiseConfig

    channel, adding = ear_policy(policy)
    denoise = base.denoise
    if adding:
        denoise = replace(denoise if denoise is not None else DenoiseConfig(),
                          noisy_share=OA_SHARE)
    # Every rescoring is accepted here (RECORD), and every span weighed passes: the thresholds
    # are applied afterwards (``said``, ``span_system``), and the rescoring and the span run
    # whatever their thresholds, so the CPU time is the default chain's.
    return replace(base, channel=channel, denoise=denoise, rescore_min_margin=RECORD,
                   span_min_margin=RECORD)


def _init_worker(policies: tuple[str, ...], model_path: str | None = None) -> None:
    from binaural_ssl.speech.engines import general_engine
    from binaural_ssl.speech.engines.whisper import WhisperConfig, WhisperEngine
    from binaural_ssl.speech.pipeline import SpeechPipeline

    engine = (general_engine('whisper') if model_path is None
              else WhisperEngine(WhisperConfig(model_path=model_path)))
    domain = load_domain()
    base = SpeechPipeline(domain, engine=engine).config
    _STATE['pipelines'] = {policy: SpeechPipeline(domain, policy_config(base, policy),
                                                  engine=engine) for policy in policies}


def _run_job(job: tuple) -> list[dict]:
    """Render one item in one condition and recognize it with every policy."""
    from binaural_ssl.speech.detector import detect_utterances

    (text, voice, in_domain, mono16, *kind), (snr_db, rt60_s), seed = job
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
               'audio_s': 0.0, 'kind': kind[0] if kind else item_kind(in_domain)}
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
        *, seed: int, jobs: int = 1, model_path: str | None = None) -> list[dict]:
    """Return one row per item, condition and policy (``_run_job``)."""
    work = [(item, condition, seed + 1000 * c + k)
            for c, condition in enumerate(conditions) for k, item in enumerate(items)]
    if jobs <= 1:
        _init_worker(policies, model_path)
        nested = [_run_job(job) for job in work]
    else:
        with multiprocessing.get_context('fork').Pool(jobs, initializer=_init_worker,
                                                      initargs=(policies, model_path)) as pool:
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


def before_system(min_margin: float | None):
    """Return today's decision as a system of ``print_negatives_table``: ``said`` only."""
    def system(row: dict) -> tuple[str, str | None]:
        sentence = said(row, min_margin)
        return ('rejected', None) if sentence is None else ('accepted', sentence)
    return system


def span_of(row: dict, sentence: str) -> float | None:
    """
    Return the recorded span margin of ``sentence`` in a row; None: not weighed.

    +inf for a sentence the recognizer read (an exact DOCKS match: no span to weigh).
    """
    result = row['result']
    if result.get('normalized_distance') == 0 and sentence == result.get('candidate'):
        return math.inf
    span = result.get('span')
    if span is None or sentence != result.get('candidate'):
        return None
    return span['margin']


def span_system(min_margin: float | None, span_min: float):
    """
    Return the three-outcome decision of a recorded row: today's, then the span test.

    Today's sentence (``said`` with ``min_margin``) is ``accepted`` when it is what the
    recognizer read or its span margin reaches ``span_min``; else ``confirm``. A sentence
    whose span was not recorded (DOCKS's inexact choice kept over a failed rescoring) is a
    ``confirm``.
    """
    def system(row: dict) -> tuple[str, str | None]:
        sentence = said(row, min_margin)
        if sentence is None:
            return 'rejected', None
        span = span_of(row, sentence)
        return ('accepted' if span is not None and span >= span_min else 'confirm'), sentence
    return system


def calibrate_span(rows: list[dict], min_margin: float | None, *,
                   max_far: float = CALIBRATION_FAR) -> float:
    """
    Return the span threshold with the most in-domain right at near-miss FAR <= ``max_far``.

    Over the recorded span margins of ``rows`` (SNRs and policies pooled; the near-miss
    classes pooled); ties go to the larger (safer) threshold.
    """
    near = near_miss_kinds()
    spans = sorted({s for r in rows if r['result'] and said(r, min_margin) is not None
                    for s in [span_of(r, said(r, min_margin))] if s is not None
                    and math.isfinite(s)})
    best, best_right = math.inf, -1
    n_near = max(sum(r['kind'] in near for r in rows), 1)
    for threshold in [-math.inf] + [math.nextafter(s, math.inf) for s in spans]:
        system = span_system(min_margin, threshold)
        outs = [(r['kind'], status_outcome(r, system)) for r in rows]
        far = 100.0 * sum(k in near and o in ('right', 'wrong') for k, o in outs) / n_near
        right = sum(k == 'domain' and o == 'right' for k, o in outs)
        if far <= max_far and right >= best_right:
            best, best_right = threshold, right
    return best


def span_points(rows: list[dict], min_margin: float | None) -> tuple[np.ndarray, np.ndarray]:
    """
    Return ``(span margins, right)`` of the rows today's decision accepts on an inexact match.

    ``right``: the sentence is the one said (never for a negative).
    """
    x, y = [], []
    for r in rows:
        sentence = said(r, min_margin) if r['result'] else None
        span = None if sentence is None else span_of(r, sentence)
        if span is not None and math.isfinite(span) and abs(span) < 1e5:
            x.append(span)
            y.append(float(sentence == r['text']))
    return np.array(x, np.float64), np.array(y, np.float64)


def fit_logistic(x: np.ndarray, y: np.ndarray, *, ridge: float = 1e-3) -> tuple[float, float]:
    """Return ``(intercept, slope)`` of a logistic regression of ``y`` (0/1) on ``x``."""
    design = np.column_stack([np.ones_like(x), x])
    w = np.zeros(2)
    for _ in range(50):
        p = 1.0 / (1.0 + np.exp(-np.clip(design @ w, -50, 50)))
        gradient = design.T @ (p - y) + ridge * w
        hessian = (design * (p * (1 - p))[:, None]).T @ design + ridge * np.eye(2)
        w -= np.linalg.solve(hessian, gradient)
    return float(w[0]), float(w[1])


def print_reliability(x: np.ndarray, y: np.ndarray, coefficients: tuple[float, float]) -> None:
    """Print the calibrated confidence against the share right, in four bins."""
    confidence = 1.0 / (1.0 + np.exp(-(coefficients[0] + coefficients[1] * x)))
    print(f'{"confidence":<12} {"n":>4} {"mean confidence":>16} {"share right":>12}')
    for low, high in ((0.0, 0.5), (0.5, 0.8), (0.8, 0.95), (0.95, 1.01)):
        inside = (confidence >= low) & (confidence < high)
        if inside.any():
            print(f'{low:4.2f}-{min(high, 1.0):4.2f}    {int(inside.sum()):4d} '
                  f'{confidence[inside].mean():16.3f} {y[inside].mean():12.3f}')


def print_roc(rows: list[dict], min_margin: float | None) -> None:
    """Print, per span threshold, the in-domain right kept and the near misses accepted (%)."""
    near = near_miss_kinds()
    print(f'{"span >=":>8} {"right kept %":>13} {"near FAR %":>11} {"other FAR %":>12}')
    n_right = max(sum(status_outcome(r, before_system(min_margin)) == 'right'
                      for r in rows if r['kind'] == 'domain'), 1)
    n_near = max(sum(r['kind'] in near for r in rows), 1)
    n_other = max(sum(r['kind'] not in near and r['kind'] != 'domain' for r in rows), 1)
    for threshold in (-math.inf, -12.0, -10.0, -8.0, -6.0, -5.0, -4.0, -3.0, -2.0, -1.0, 0.0):
        outs = [(r['kind'], status_outcome(r, span_system(min_margin, threshold)))
                for r in rows]
        right = sum(k == 'domain' and o == 'right' for k, o in outs)
        near_far = sum(k in near and o in ('right', 'wrong') for k, o in outs)
        other = sum(k not in near and k != 'domain' and o in ('right', 'wrong')
                    for k, o in outs)
        print(f'{threshold:8g} {100.0 * right / n_right:13.1f} {100.0 * near_far / n_near:11.1f} '
              f'{100.0 * other / n_other:12.1f}')


def print_separation(rows: list[dict], min_margin: float | None) -> None:
    """
    Print what separates near misses from right sentences among today's accepted ones.

    Of the renderings today's decision accepts without an exact match, per group (in-domain
    right, in-domain wrong, near miss, other negatives): the quantiles (10, 25, 50, 75, 90 %)
    of the span margin, the rescoring margin and the margin to the runner-up.
    """
    near = near_miss_kinds()
    groups: dict[str, list] = {'right': [], 'wrong': [], 'near miss': [], 'other neg.': []}
    for r in rows:
        sentence = said(r, min_margin) if r['result'] else None
        span = None if sentence is None else span_of(r, sentence)
        if sentence is None or span == math.inf:
            continue
        group = ('right' if sentence == r['text'] else 'wrong') if r['kind'] == 'domain' \
            else 'near miss' if r['kind'] in near else 'other neg.'
        rescored = r['result'].get('rescored') or {}
        groups[group].append((span if span is not None else np.nan,
                              rescored.get('margin', np.nan), rescored.get('runner_up', np.nan)))
    print(f'{"accepted, inexact":<18} {"n":>4}  ' + '  '.join(
        f'{name + " q10/25/50/75/90":<36}' for name in ('span', 'margin', 'runner-up')))
    for group, values in groups.items():
        v = np.array(values, np.float64).reshape(-1, 3)
        cells = []
        for k in range(3):
            x = v[:, k][np.isfinite(v[:, k]) & (np.abs(v[:, k]) < 1e5)]
            q = np.percentile(x, [10, 25, 50, 75, 90]) if x.size else [np.nan] * 5
            cells.append(' '.join(f'{value:6.2f}' for value in q))
        print(f'{group:<18} {len(values):4d}  ' + '  '.join(f'{c:<36}' for c in cells))


def status_outcome(row: dict, system) -> str:
    """Return ``right``, ``wrong``, ``confirm`` or ``rejected`` of a row under ``system``."""
    status, sentence = system(row)
    if status != 'accepted':
        return status
    return 'right' if sentence == row['text'] else 'wrong'


NEGATIVE_KINDS = ('sub_in', 'sub_out', 'delete', 'insert', 'near', 'unrelated', 'babble',
                  'music')
"""The negative classes of ``print_negatives_table`` (``near``: the four near-miss ones)."""


def print_negatives_table(rows: list[dict], systems: dict, *, seed: int) -> None:
    """
    Print the in-domain outcomes and the FAR of every negative class per SNR and system.

    ``systems``: label -> ``system(row) -> (status, sentence)``. Per SNR (policies pooled):
    the in-domain renderings' accepted right, accepted wrong and confirm shares; each
    negative class's accepted share (FAR) and confirm share; 95 % bootstrap intervals over
    renderings.
    """
    rng = np.random.default_rng(seed)

    def share(outcomes, wanted):
        values = [100.0 * (o in wanted) for o in outcomes]
        return stats.estimate_interval(values, rng) if values else (np.nan,) * 3

    print(f'{"SNR dB":>6} {"system":<22} {"set":<10} {"n":>4} {"accepted right/FAR %":<21} '
          f'{"accepted wrong %":<18} {"confirm %":<18}')
    for snr_db in dict.fromkeys(r['snr_db'] for r in rows):
        cell = [r for r in rows if r['snr_db'] == snr_db]
        for label, system in systems.items():
            for kind in ('domain',) + NEGATIVE_KINDS:
                group = [r for r in cell if r['kind'] == kind
                         or (kind == 'near' and r['kind'] in near_miss_kinds())]
                if not group:
                    continue
                outs = [status_outcome(r, system) for r in group]
                first = share(outs, ('right',) if kind == 'domain' else ('right', 'wrong'))
                wrong = _fmt(share(outs, ('wrong',))) if kind == 'domain' else '-'
                print(f'{snr_db:6g} {label:<22} {kind:<10} {len(group):4d} {_fmt(first):<21} '
                      f'{wrong:<18} {_fmt(share(outs, ("confirm",))):<18}', flush=True)
    print('# FAR: accepted (published on /asr/sentence) out of the class; confirm: the '
          'sentence offered for confirmation, not published; [95 % bootstrap interval over '
          'renderings]; near: sub_in + sub_out + delete + insert')


def near_miss_kinds() -> tuple[str, ...]:
    """Return the near-miss classes (``near_miss.CLASSES``)."""
    from binaural_ssl.lab.benchmarks.near_miss import CLASSES

    return CLASSES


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


def word_accuracy(row: dict) -> float:
    """
    Return 100 * (1 - WER) of the first hypothesis against the sentence (NaN: not recorded).

    Word-level Levenshtein distance over the sentence's word count; no hypothesis is all
    deletions (0 %), and a long wrong one can go below 0 %.
    """
    result = row['result']
    if result is None:
        return 0.0 if row.get('detected') is False else math.nan
    if 'hypotheses' not in result:
        return math.nan
    ref = row['text'].split()
    hyp = result['hypotheses'][0].split() if result['hypotheses'] else []
    previous = list(range(len(hyp) + 1))
    for i, word in enumerate(ref, 1):
        current = [i]
        for j, other in enumerate(hyp, 1):
            current.append(min(previous[j] + 1, current[j - 1] + 1,
                               previous[j - 1] + (word != other)))
        previous = current
    return 100.0 * (1.0 - previous[-1] / max(len(ref), 1))


def paired_difference(rows: list[dict], baseline: list[dict], rng: np.random.Generator,
                      min_margin: float | None) -> dict:
    """
    Return ``rows`` minus ``baseline`` in points, ``(value, low, high)`` each, paired.

    Renderings are paired by ``(text, voice, seed)`` (the same audio heard by two policies)
    and resampled together: ``right`` accepted right and ``wrong`` accepted wrong of the
    in-domain ones, ``far`` of the out-of-domain ones, ``words`` the word accuracy.
    """
    base = {(r['text'], r['voice'], r['seed']): r for r in baseline}
    pairs = [(r, base[(r['text'], r['voice'], r['seed'])]) for r in rows
             if (r['text'], r['voice'], r['seed']) in base]

    def delta(kind, in_domain, wanted):
        if kind == 'words':
            values = [word_accuracy(a) - word_accuracy(b) for a, b in pairs if a['in_domain']]
        else:
            values = [100.0 * ((outcome(a, min_margin) in wanted)
                               - (outcome(b, min_margin) in wanted))
                      for a, b in pairs if a['in_domain'] == in_domain]
        return stats.estimate_interval(values, rng) if values else (np.nan,) * 3

    return {'right': delta('right', True, ('right',)), 'wrong': delta('wrong', True, ('wrong',)),
            'far': delta('far', False, ('right', 'wrong')), 'words': delta('words', True, ())}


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
    words = [word_accuracy(r) for r in rows if r['in_domain']]
    return {'n_in': len(ind), 'n_ood': len(ood),
            'words': stats.estimate_interval(words, rng) if words else (np.nan,) * 3,
            'ser': share(ind, ('wrong', 'rejected')), 'right': share(ind, ('right',)),
            'wrong': share(ind, ('wrong',)), 'far': share(ood, ('right', 'wrong')),
            'rtf': sum(r['cpu_s'] for r in rows) / audio if audio else np.nan}


def _fmt(figure: tuple) -> str:
    value, low, high = figure
    return f'{value:5.1f} [{low:4.1f}-{high:5.1f}]'


def _fmt_signed(figure: tuple) -> str:
    value, low, high = figure
    return f'{value:+5.1f} [{low:+5.1f} {high:+5.1f}]'


def print_table(rows: list[dict], systems: dict[str, float | None], *, seed: int) -> None:
    """Print one line per condition, policy and system (label -> rescoring margin)."""
    rng = np.random.default_rng(seed)
    print(f'{"SNR dB":>6} {"RT60":>4} {"policy":<10} {"system":<16} {"SER %":<18} '
          f'{"accepted right %":<18} {"accepted wrong %":<18} {"FAR %":<18} '
          f'{"words %":<18} {"RTF":>5}')
    conditions = list(dict.fromkeys((r['snr_db'], r['rt60_s']) for r in rows))
    policies = list(dict.fromkeys(r['policy'] for r in rows))
    for snr_db, rt60_s in conditions:
        for policy in policies:
            cell = [r for r in rows
                    if (r['snr_db'], r['rt60_s'], r['policy']) == (snr_db, rt60_s, policy)]
            for label, margin in systems.items():
                s = summarize(cell, rng, margin)
                print(f'{snr_db:6g} {rt60_s:4g} {policy:<10} {label:<16} {_fmt(s["ser"]):<18} '
                      f'{_fmt(s["right"]):<18} {_fmt(s["wrong"]):<18} {_fmt(s["far"]):<18} '
                      f'{_fmt(s["words"]):<18} {s["rtf"]:5.3f}', flush=True)
    cells = max(len(conditions) * len(policies), 1)
    n_in = sum(r['in_domain'] for r in rows) // cells
    print(f'# per cell: {n_in} in-domain and {len(rows) // cells - n_in} out-of-domain '
          'renderings; [95 % bootstrap interval over renderings]; words: word accuracy of '
          "Whisper's first hypothesis (1 - WER, in-domain); RTF: CPU s per s of audio, "
          'front end to decision (rescoring included)')
    if len(policies) < 2:
        return
    print(f'# paired differences from {policies[0]} (points; the same renderings, paired '
          'bootstrap)')
    print(f'{"SNR dB":>6} {"RT60":>4} {"policy":<10} {"system":<16} {"d right":<20} '
          f'{"d wrong":<20} {"d FAR":<20} {"d words":<20}')
    for snr_db, rt60_s in conditions:
        cells = {policy: [r for r in rows if (r['snr_db'], r['rt60_s'], r['policy'])
                          == (snr_db, rt60_s, policy)] for policy in policies}
        for policy in policies[1:]:
            for label, margin in systems.items():
                d = paired_difference(cells[policy], cells[policies[0]], rng, margin)
                print(f'{snr_db:6g} {rt60_s:4g} {policy:<10} {label:<16} '
                      + ' '.join(f'{_fmt_signed(d[k]):<20}'
                                 for k in ('right', 'wrong', 'far', 'words')), flush=True)


def fan_main(args) -> int:
    """Run ``--condition fan`` (``asr_table``'s parser); return 0."""
    from binaural_ssl.lab.sim import tts

    full = bool(args.full)
    voices = args.eval_voices.split(',') if args.eval_voices else list(tts.EVAL_VOICES)
    snrs = args.snr or list(SNR_DB)
    rt60s = args.rt60 or [0.6]
    policies = tuple(args.policies or POLICIES)
    unknown = [p for p in policies if ear_policy(p)[0] not in EAR_POLICIES
               or ear_policy(p)[0] == 'ssl']
    if unknown:
        raise ParameterError(f'--policies: unknown or azimuth-bound policy {unknown[0]!r} '
                             f'(one of {", ".join(p for p in EAR_POLICIES if p != "ssl")}, '
                             f'each also as EAR{OA_SUFFIX})')
    model_path = getattr(args, 'whisper_model', None)
    if model_path is not None:
        from binaural_ssl.model_files import whisper_model_folder

        try:
            whisper_model_folder(model_path)
        except ModelError as exc:
            raise ParameterError(f'--whisper-model: {exc}') from None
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
    negatives = getattr(args, 'negatives', None)
    if negatives:
        per_class = getattr(args, 'per_class', None) or (12 if full else 4)
        evaluation += negative_material(split='eval', per_class=per_class, n_noise=3,
                                        voices=voices, seed=args.seed + 2)
        calibration += negative_material(split='train', per_class=per_class, n_noise=3,
                                         voices=calib_voices, seed=args.seed + 3)
    print(f'# binaural-ssl benchmark asr --condition fan: {len(evaluation)} eval utterances '
          f'({", ".join(voices)}), {len(calibration)} calibration utterances '
          f'({", ".join(calib_voices)}) x {len(conditions)} conditions x policies '
          f'{", ".join(policies)}{"; Whisper model " + model_path if model_path else ""}'
          f'; talker {AZIMUTH_RANGE_DEG[0]:g}-{AZIMUTH_RANGE_DEG[1]:g} deg '
          'off the nose, KEMAR in a room, SNR at the ear facing the talker', flush=True)
    t0 = time.time()
    records = getattr(args, 'records', None)
    if records:
        # A recorded run decided again (its --json file): nothing is rendered.
        recorded = json.loads(Path(records).read_text(encoding='utf-8'))
        calib_rows, rows = recorded['calibration'], recorded['eval']
        print(f'# decided again from the records of {records}: {len(rows)} eval and '
              f'{len(calib_rows)} calibration rows (the options above describe this run, '
              'not necessarily the recorded one)')
    else:
        calib_rows = run(calibration, conditions, policies, seed=args.seed + 50000,
                         jobs=args.jobs, model_path=model_path)
        rows = run(evaluation, conditions, policies, seed=args.seed, jobs=args.jobs,
                   model_path=model_path)
    tuned = calibrate_margin(calib_rows)
    shipped = CALIBRATION['whisper'].rescore_min_margin
    print(f'# rescoring margin: shipped {shipped:g}; calibrated on the calibration voices '
          f'(most right at FAR <= {CALIBRATION_FAR:g} %, all conditions and policies pooled) '
          f'{tuned:g}')
    if negatives:
        span_shipped = CALIBRATION['whisper'].span_min_margin
        span_tuned = {far: calibrate_span(calib_rows, shipped, max_far=far)
                      for far in SPAN_CALIBRATION_FARS}
        print(f'# span margin: shipped {span_shipped}; calibrated on the calibration voices '
              '(most right at near-miss FAR <= the limit, SNRs pooled) '
              + ', '.join(f'{value:g} (FAR <= {far:g} %)' for far, value in span_tuned.items()))
        print('# calibration voices:')
        print_separation(calib_rows, shipped)
        print('# eval voices:')
        print_separation(rows, shipped)
        print('# span threshold against the right sentences kept and the negatives accepted '
              '(eval voices, SNRs pooled; kept: of those today accepts right)')
        print_roc(rows, shipped)
        coefficients = fit_logistic(*span_points(calib_rows, shipped))
        print(f'# span confidence: logistic fitted on the calibration voices '
              f'(intercept, slope) = ({coefficients[0]:.3f}, {coefficients[1]:.3f}); shipped '
              f'{CALIBRATION["whisper"].span_confidence}; on the eval voices:')
        print_reliability(*span_points(rows, shipped), coefficients)
        if CALIBRATION['whisper'].span_confidence is not None:
            print('# the shipped span confidence on the eval voices:')
            print_reliability(*span_points(rows, shipped), CALIBRATION['whisper'].span_confidence)
        systems = {f'today {shipped:g}': before_system(shipped)}
        if span_shipped is not None:
            systems[f'span {span_shipped:g}'] = span_system(shipped, span_shipped)
        for far, value in span_tuned.items():
            systems[f'span {value:g} (<={far:g}%)'] = span_system(shipped, value)
        print_negatives_table(rows, systems, seed=args.seed)
    else:
        print_table(rows, {'DOCKS': None, f'rescored {shipped:g}': shipped,
                           f'rescored {tuned:g}': tuned}, seed=args.seed)
    print(f'wall time {time.time() - t0:.0f} s')
    if args.json:
        Path(args.json).write_text(json.dumps({'eval': rows, 'calibration': calib_rows},
                                              indent=1), encoding='utf-8')
    return 0
