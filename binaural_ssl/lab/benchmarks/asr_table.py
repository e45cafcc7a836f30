"""
The paper's Table I on our own material: ``binaural-ssl benchmark asr [--quick|--full]``.

The domain corpus is synthesized with several offline voices (``binaural_ssl.lab.sim.tts``) and
recognized in two conditions: ``clean`` (the voice's mono signal, headset-like) and
``binaural`` (rendered with the KEMAR head at a listening angle, plus fan ego noise, cut by the
utterance detector, reduced to the louder ear and denoised). Rows: pocketsphinx with its
general language model (the raw recognizer, "Sp + NG"), pocketsphinx with the JSGF grammar of
the domain ("Sp + FSG"), pocketsphinx with a unigram model of the domain words (analog of
"Go + WoLi"), DOCKS on the 1-best, DOCKS on the 10-best (analog of "Go + SeLi (DOCKS)"),
DOCKS on the 10-best with the phone loop's phones as a second witness (our pure DOCKS,
``DocksMatcher.match``) and DOCKS on the 10-best plus the grammar decode's sentence (analog
of "Go + Sp-HMM + FSG", pocketsphinx's default mode). Then the same for Whisper tiny.en
(``binaural_ssl.speech.engines.whisper``), a strong general recognizer as Google's was in the
paper: its raw 1-best ("Wh", the analog of "Go"), DOCKS on its 1-best and 10-best (the analog
of "Go + SeLi (DOCKS)" itself), with the phone loop (the package default) and with the grammar
sentence. Columns: WER and SER in %. These rows never reject (as in the paper).

``--condition room`` measures the closed-loop demo's condition in-process instead: the shipped
eval utterances and a few out-of-domain sentences rendered with the KEMAR head at 50 deg in a
room (RT60 0.3 s, speech 60 dB SPL, fan 45 dB SPL), cut by the utterance detector and
recognized by ``SpeechPipeline``; it prints SER, accept rate and FAR for pure DOCKS and for the
grammar-hypothesis mode, at the package defaults and calibrated on the shipped train
utterances (``--pool-free FREE.json`` adds a free-field run's calibration records).

Rejection: the thresholds (DOCKS's normalised phoneme distance, alone and together with the
grammar-verification gap of ``binaural_ssl.speech.verify``) are calibrated on the train voices
(lowest FAR with FRR <= 5 % on correctly matched in-domain utterances) and then measured on the
eval voices (FRR on in-domain sentences, FAR on ``config/out_of_domain.txt``). Also printed:
the real-time factor of the whole chain (CPU time on one core / audio duration) and the time to
match a 10-best list against 1000 domain sentences.
"""

import argparse
from dataclasses import astuple, replace
import json
import math
import multiprocessing
from pathlib import Path
import sys
import time

from binaural_ssl.config_files import config_file
from binaural_ssl.domain import default_domain_path, load_domain
from binaural_ssl.errors import DataFormatError
from binaural_ssl.lab.benchmarks import one_line_errors
from binaural_ssl.speech.calibration import (calibrate, calibrate_to_targets,
                                             calibrate_with_margin, calibrated, CALIBRATION,
                                             default_mode, Evidence, evidence_rates, FAILED,
                                             GAP_RULE, margin_gated, MAX_FRR, NO_REJECTION,
                                             Thresholds)
from binaural_ssl.speech.engines import DEFAULT_ENGINE, ENGINES
import numpy as np

# Table I rows and their record keys.
TABLE_ROWS = {'Sp + NG (raw)': 'raw', 'Sp + FSG': 'fsg', 'Sp + WoLi (word list)': 'words',
              'DOCKS 1-best': 'docks1', 'DOCKS 10-best': 'docks10',
              'DOCKS 10-best + phones': 'docks10p', 'DOCKS 10-best + Sp-FSG': 'docks_fsg',
              'Wh (raw)': 'wh_raw', 'Wh + DOCKS 1-best': 'wh_docks1',
              'Wh + DOCKS 10-best': 'wh_docks10', 'Wh + DOCKS 10-best + phones': 'wh_docks10p',
              'Wh + DOCKS 10-best + Sp-FSG': 'wh_docks_fsg'}
# Systems of the grammar-hypothesis mode (the grammar decode's sentence joins the N-best).
GRAMMAR_KEYS = ('docks_fsg', 'wh_docks_fsg')
# Systems whose records carry the N-best margin of their engine's default mode.
MARGIN_KEYS = ('docks_fsg', 'wh_docks10p')
# Each engine's N-best in a record.
NBEST_KEYS = {'pocketsphinx': 'nbest', 'whisper': 'wh_nbest'}
CONDITIONS = ('clean', 'binaural')
PAD_S = 0.5
ROOM_DEFAULTS = {'azimuth_deg': 50.0, 'rt60_s': 0.3, 'speech_db': 60.0, 'noise_db': 45.0}


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog='binaural-ssl benchmark asr', description=__doc__
                                     .split('\n\n')[0])
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument('--quick', action='store_true',
                      help='a subset (default): a few minutes on 2 cores')
    mode.add_argument('--full', action='store_true',
                      help='all domain sentences and all out-of-domain sentences')
    parser.add_argument('--sentences', type=int, default=None,
                        help='in-domain sentences per voice (quick 24, full all)')
    parser.add_argument('--ood', type=int, default=None,
                        help='out-of-domain sentences per voice (quick 10, full all)')
    parser.add_argument('--eval-voices', default=None,
                        help='comma-separated voices measured (default: tts.EVAL_VOICES)')
    parser.add_argument('--calib-voices', default=None,
                        help='comma-separated voices for threshold calibration '
                             '(default: 2 of tts.TRAIN_VOICES in quick mode, all in full)')
    parser.add_argument('--condition', choices=('free', 'room', 'fan'), default='free',
                        help='free: Table I in the free field (default); room: the '
                             "closed-loop demo's condition (KEMAR in a room, shipped "
                             'utterances, pure DOCKS vs. the grammar-hypothesis mode); fan: '
                             'strong ego noise at the SNRs of --snr, per ear policy')
    parser.add_argument('--azimuth-deg', type=float, default=None,
                        help='head-relative talker azimuth of the binaural condition '
                             "(default 45, the paper's best listening angle; room 50)")
    parser.add_argument('--speech-db', type=float, default=60.0, help='speech level, dB SPL')
    parser.add_argument('--noise-db', type=float, default=None,
                        help='fan ego noise level at the ears, dB SPL (default 40; room 45)')
    parser.add_argument('--rt60', type=float, nargs='+', default=None,
                        help='room reverberation time(s), s: --condition room takes one '
                             '(default 0.3), fan one condition per value (default 0.6)')
    parser.add_argument('--snr', type=float, nargs='+', default=None,
                        help='--condition fan: SNRs at the ear facing the talker, dB '
                             '(default 20 10 5 0)')
    parser.add_argument('--policies', nargs='+', default=None,
                        help='--condition fan: ear policies (default louder mix beam; '
                             'bands too; EAR+oa: with observation adding)')
    parser.add_argument('--negatives', choices=('near-miss',), default=None,
                        help='--condition fan: add hard negatives made from the domain (near '
                             'misses: one content word substituted, deleted or inserted; '
                             'babble; music) and print FAR per class and SNR')
    parser.add_argument('--per-class', type=int, default=None,
                        help='--negatives: near misses per class and split (quick 4)')
    parser.add_argument('--records', metavar='RUN.json', default=None,
                        help='--condition fan: decide the records of an earlier run (its '
                             '--json file) again instead of rendering')
    parser.add_argument('--whisper-model', metavar='DIR', default=None,
                        help='--condition fan: a CTranslate2 Whisper model folder instead of '
                             'the shipped tiny.en')
    parser.add_argument('--repeats', type=int, default=2,
                        help='renderings per utterance in --condition room (default 2)')
    parser.add_argument('--pool-free', metavar='FREE.json', default=None,
                        help='--condition room: also calibrate on the calibration records of '
                             'a free-field run (its --json file), as the package defaults are')
    parser.add_argument('--engine', choices=sorted(ENGINES), default=DEFAULT_ENGINE,
                        help='--condition room: the recognizer of the N-best (the free field '
                             'measures both)')
    parser.add_argument('--no-denoise', action='store_true',
                        help='skip spectral subtraction before decoding')
    parser.add_argument('--jobs', type=int, default=1, help='worker processes (default 1)')
    parser.add_argument('--seed', type=int, default=2018)
    parser.add_argument('--json', metavar='PATH', default=None,
                        help='also write every per-utterance record to this JSON file')
    return parser


# Worker state (one set of engines per process).
_STATE: dict = {}


def _init_worker(domain: list[str], denoise: bool) -> None:
    from binaural_ssl.speech.engines import make_engine
    from binaural_ssl.speech.engines.pocketsphinx import PocketSphinxConfig
    from binaural_ssl.speech.pipeline import SpeechConfig, SpeechPipeline

    jsgf = config_file('domain.jsgf')
    same_domain = load_domain(default_domain_path()) == domain
    # The pocketsphinx rows' chain (its general-LM N-best, the grammar mode's evidence); the
    # Whisper rows decode the same prepared ear with _STATE['whisper'].
    sweep = SpeechConfig(reject_threshold=1.0, min_gap=None, denoise=_denoise(denoise))
    _STATE['pipeline'] = SpeechPipeline(domain, replace(sweep, grammar_hypothesis=True),
                                        engine='pocketsphinx')
    from binaural_ssl.speech.verify import GrammarVerifier

    _STATE['verifier'] = GrammarVerifier(domain)
    _STATE['fsg'] = make_engine('pocketsphinx', config=PocketSphinxConfig(
        mode='jsgf', nbest=1, jsgf_path=str(jsgf) if same_domain and jsgf.is_file() else None),
        domain=domain)
    _STATE['words'] = make_engine('pocketsphinx', config=PocketSphinxConfig(
        mode='words', nbest=1), domain=domain)
    _STATE['whisper'] = make_engine('whisper')
    # Whisper's N-best margin of the default system (its own engine, no tests of its own).
    _STATE['wh_pipeline'] = SpeechPipeline(domain, replace(
        sweep, grammar_hypothesis=False, phone_hypothesis=False, min_margin=None),
        engine=_STATE['whisper'])


def _denoise(on: bool):
    from binaural_ssl.speech.enhance import DenoiseConfig

    return DenoiseConfig() if on else None


def _run_item(item: tuple) -> dict:
    """Recognize one (text, voice, in_domain, mono, rate, seed) item in both conditions."""
    from binaural_ssl.audio import resample
    from binaural_ssl.lab.sim.render import render_source
    from binaural_ssl.speech.channels import select_channel
    from binaural_ssl.speech.detector import detect_utterances
    from binaural_ssl.speech.pipeline import finite_or_flag

    text, voice, in_domain, mono, rate, seed, options = item
    pipeline = _STATE['pipeline']
    mono16 = resample(np.asarray(mono, np.float32), from_rate_hz=rate, to_rate_hz=16000)
    mono16 = mono16 / max(float(np.max(np.abs(mono16))), 1e-9) * 0.3
    pad = np.zeros(int(PAD_S * 16000), np.float32)
    record = {'text': text, 'voice': voice, 'in_domain': in_domain}
    for condition in CONDITIONS:
        t_cpu = time.process_time()
        if condition == 'clean':
            signal = np.concatenate([pad, mono16, pad])
            ear = pipeline.prepare(signal)
            channel = 'mono'
            detected = True
            audio_s = signal.size / 16000
        else:
            rng = np.random.default_rng(seed)
            binaural = render_source(np.concatenate([pad, mono16, pad]), source_rate_hz=16000,
                                     azimuth_deg=options['azimuth_deg'],
                                     speech_db_spl=options['speech_db'],
                                     ego_noise_db_spl=options['noise_db'], rng=rng)
            audio_s = binaural.shape[0] / 16000
            t_cpu = time.process_time()
            utterances = detect_utterances(binaural, sample_rate_hz=16000)
            detected = bool(utterances)
            if utterances:
                first, last = utterances[0], utterances[-1]
                start = int(round(first.start_s * 16000))
                end = int(round(last.end_s * 16000))
                segment = binaural[start:end]
                floor = first.noise_floor
            else:
                segment, floor = binaural, None
            picked, channel = select_channel(segment, 'louder', noise_floor=floor)
            ear = pipeline.prepare(picked)
        front_cpu_s = time.process_time() - t_cpu
        hypotheses = pipeline.engine.decode(ear) if detected else []
        texts = [h.text for h in hypotheses]
        match10 = pipeline.matcher.match(texts)
        t_verify = time.process_time()
        verification = _STATE['verifier'].verify(ear) if detected else None
        verify_cpu_s = time.process_time() - t_verify
        gap = verification.gap if detected else -np.inf
        phones = verification.phones if detected else ()
        match10p = pipeline.matcher.match(texts, phones)
        # "DOCKS + Sp-FSG": the grammar decode's sentence as one more hypothesis (pipeline's
        # grammar_hypothesis mode with its phone witness), rejection on the distance of the
        # N-best or the phones to it, the gap and the margin.
        combined = pipeline.decide(texts, grammar_sentence=(verification.grammar_sentence
                                                            if verification else None),
                                   grammar_hypothesis=True, thresholds=NO_REJECTION,
                                   phones=phones)
        alternative, margin = pipeline.nbest_alternative(
            ear, texts, verification.grammar_path if verification else None)
        chain_cpu_s = time.process_time() - t_cpu
        # Whisper's chain: the same front end, Whisper's 10-best and DOCKS ("Go + SeLi").
        t_cpu = time.process_time()
        whisper = [h.text for h in _STATE['whisper'].decode(ear)] if detected else []
        wh_match10 = pipeline.matcher.match(whisper)
        wh_chain_cpu_s = front_cpu_s + time.process_time() - t_cpu
        wh_match10p = pipeline.matcher.match(whisper, phones)
        t_margin = time.process_time()
        _, wh_margin = (_STATE['wh_pipeline'].reading_margin(ear, wh_match10p.sentence, whisper)
                        if wh_match10p.sentence else (None, -math.inf))
        wh_margin_cpu_s = time.process_time() - t_margin
        wh_combined = pipeline.decide(whisper, grammar_sentence=(
            verification.grammar_sentence if verification else None), grammar_hypothesis=True,
            thresholds=NO_REJECTION, phones=phones)
        match1 = pipeline.matcher.match(texts[:1])
        fsg = _STATE['fsg'].decode(ear) if detected else []
        words = _STATE['words'].decode(ear) if detected else []
        record[condition] = {
            'detected': detected, 'channel': channel, 'audio_s': audio_s,
            'chain_cpu_s': chain_cpu_s,
            'raw': texts[0] if texts else '',
            'nbest': texts,
            'fsg': fsg[0].text if fsg else '',
            'words': words[0].text if words else '',
            'docks1': match1.sentence or '',
            'docks10': match10.sentence or '',
            'docks10_norm_distance': (1.0 if match10.normalized_distance is None
                                      else match10.normalized_distance),
            'docks10p': match10p.sentence or '',
            'docks10p_norm_distance': (1.0 if match10p.normalized_distance is None
                                       else match10p.normalized_distance),
            'docks_fsg': combined.candidate or '',
            'docks_fsg_norm_distance': (1.0 if combined.normalized_distance is None
                                        else combined.normalized_distance),
            'gap': float(gap) if np.isfinite(gap) else -1e6,
            'phones': list(phones),
            'segment_gaps': list(verification.segment_gaps) if detected else [],
            'grammar_complete': bool(verification) and pipeline.is_domain_sentence(
                verification.grammar_sentence),
            'nbest_margin': finite_or_flag(margin),
            'nbest_alternative': alternative.text if alternative else None,
            'verify_cpu_s': verify_cpu_s,
            'wh_chain_cpu_s': wh_chain_cpu_s,
            'wh_margin': finite_or_flag(wh_margin),
            'wh_margin_cpu_s': wh_margin_cpu_s,
            'wh_raw': whisper[0] if whisper else '',
            'wh_nbest': whisper,
            'wh_docks1': pipeline.matcher.match(whisper[:1]).sentence or '',
        }
        for key, sentence, norm in (
                ('wh_docks10', wh_match10.sentence, wh_match10.normalized_distance),
                ('wh_docks10p', wh_match10p.sentence, wh_match10p.normalized_distance),
                ('wh_docks_fsg', wh_combined.candidate, wh_combined.normalized_distance)):
            record[condition][key] = sentence or ''
            record[condition][f'{key}_norm_distance'] = 1.0 if norm is None else norm
    return record


def _wer(reference: str, hypothesis: str) -> tuple[int, int]:
    from rapidfuzz.distance import Levenshtein

    ref, hyp = reference.split(), hypothesis.split()
    return Levenshtein.distance(ref, hyp), len(ref)


def _table(records: list[dict], condition: str) -> dict[str, tuple[float, float]]:
    out = {}
    inside = [r for r in records if r['in_domain']]
    for row, key in TABLE_ROWS.items():
        errors = words = wrong = 0
        for r in inside:
            e, n = _wer(r['text'], r[condition][key])
            errors, words = errors + e, words + n
            wrong += r[condition][key] != r['text']
        out[row] = (100.0 * errors / max(words, 1), 100.0 * wrong / max(len(inside), 1))
    return out


def record_gap(segment_gaps, rule) -> float:
    """
    Return a record's worst-word verification score under ``rule``, -1e6 where not finite.

    From the stored ``(gap, frames)`` segments, so that records of either rule's pipeline are
    re-scored by any rule (``binaural_ssl.speech.verify.scored_gap``).
    """
    from binaural_ssl.speech.verify import scored_gap

    return scored_gap(segment_gaps, rule)


def rendering_evidence(records: list[dict], key: str = 'docks10',
                       gap_rule=None) -> list[Evidence]:
    """
    Return ``calibrate``'s evidence of every record and condition (``key``: the system).

    The gap is the worst word's score under ``gap_rule`` (``record_gap``; ``None``: the
    system's mode's, ``GAP_RULE``), -1e6 where verification fails at any gap
    (``grammar_path_fails``: a partial grammar path in the grammar-hypothesis systems,
    ``GRAMMAR_KEYS``).
    """
    from binaural_ssl.speech.pipeline import grammar_path_fails

    combine = key in GRAMMAR_KEYS
    rule = GAP_RULE[combine] if gap_rule is None else gap_rule
    return [Evidence(r['in_domain'], r[c][key] == r['text'], r[c][f'{key}_norm_distance'],
                     FAILED if grammar_path_fails(combine, r[c]['grammar_complete'])
                     else record_gap(r[c]['segment_gaps'], rule))
            for r in records for c in CONDITIONS]


def rendering_margins(records: list[dict]) -> np.ndarray:
    """
    Return the N-best margin of every record and condition, in ``rendering_evidence``'s order.

    ``binaural_ssl.speech.verify.nbest_margin`` of the grammar path; 1e6 (nothing competes)
    for records written before the margin existed.
    """
    return np.array([r[c].get('nbest_margin', 1e6) for r in records for c in CONDITIONS],
                    dtype=np.float64)


def _print_whisper_margin_rejection(records_calib: list[dict], records: list[dict],
                                    defaults: tuple[float, float | None]) -> None:
    """Print the default system's rejection with Whisper's N-best margin (two calibrations)."""
    evidence_calib = whisper_margin_evidence(records_calib)
    for label, (max_d, min_m) in (
            ('distance + Whisper N-best margin, lowest FAR', calibrate(evidence_calib)),
            ('distance + Whisper N-best margin, centred in the targets',
             calibrate_to_targets(evidence_calib)),
            ('package defaults of whisper', defaults)):
        margin_text = 'no margin test' if min_m is None else f'min margin {min_m:.3f}'
        _print_setting(f'{label}: max distance {max_d:.4f}, {margin_text}',
                       lambda rs: evidence_rates(whisper_margin_evidence(rs), max_d, min_m),
                       records_calib, records, train_frr_ok=False)


def _print_setting(head: str, rates, records_calib: list[dict], records: list[dict], *,
                   train_frr_ok: bool = True) -> None:
    """
    Print one rejection setting: ``head``, its rates on the train and eval voices, per condition.

    ``rates(records)`` gives ``(FAR, FRR, FRR(ok))`` in %; the train line shows FRR(ok)
    (``train_frr_ok``) or FRR.
    """
    far_c, frr_c, frr_ok_c = rates(records_calib)
    far, frr, frr_ok = rates(records)
    n_in = sum(r['in_domain'] for r in records) * len(CONDITIONS)
    n_ood = len(records) * len(CONDITIONS) - n_in
    train = f'FRR(ok) {frr_ok_c:.1f}' if train_frr_ok else f'FRR {frr_c:.1f}'
    print(f'{head} (train voices: FAR {far_c:.1f} %, {train} %)')
    print(f'  eval voices: FAR {far:.1f} % of {n_ood} out-of-domain, FRR {frr:.1f} % of '
          f'{n_in} in-domain, FRR(ok) {frr_ok:.1f} %')
    _print_rates_by_condition(records, rates)


def _print_rates_by_condition(records: list[dict], rates) -> None:
    """Print FAR / FRR / FRR(ok) of each condition alone (clean, binaural): ``rates(records)``."""
    for condition in CONDITIONS:
        single = [{**r, **{c: r[condition] for c in CONDITIONS}} for r in records]
        far, frr, frr_ok = rates(single)
        print(f'    {condition}: FAR {far:.1f} %, FRR {frr:.1f} %, FRR(ok) {frr_ok:.1f} %')


def rejection_rates(records: list[dict], max_distance: float,
                    min_gap: float | None = None, key: str = 'docks10',
                    gap_rule: str | None = None,
                    min_margin: float | None = None) -> tuple[float, float, float]:
    """
    Return (FAR, FRR over all in-domain, FRR over correctly matched in-domain) in %.

    ``min_margin``: also reject below this N-best margin (``margin_gated``; needs a gap test).
    """
    evidence = margin_gated(rendering_evidence(records, key, gap_rule),
                            rendering_margins(records), min_margin)
    return evidence_rates(evidence, max_distance, min_gap)


def whisper_margin_evidence(records: list[dict], key: str = 'wh_docks10p'
                            ) -> list[Evidence]:
    """
    Return ``calibrate``'s evidence of a Whisper system with its N-best margin as the gap.

    The margin (``SpeechPipeline.reading_margin``, stored as ``wh_margin``) is tested as the
    gap is: accepted at >= the minimum; -1e6 where nothing was decoded.
    """
    return [Evidence(r['in_domain'], r[c][key] == r['text'], r[c][f'{key}_norm_distance'],
                     r[c]['wh_margin']) for r in records for c in CONDITIONS]


def _match_time_ms(domain: list[str]) -> float:
    from binaural_ssl.speech.docks import DocksMatcher

    rng = np.random.default_rng(0)
    words = sorted({w for s in domain for w in s.split()})
    big = list(domain)
    while len(big) < 1000:
        big.append(' '.join(rng.choice(words, size=int(rng.integers(3, 8)))))
    matcher = DocksMatcher(big[:1000])
    hyps = [' '.join(rng.choice(words, size=5)) for _ in range(10)]
    matcher.match(hyps)
    times = []
    for _ in range(50):
        t0 = time.perf_counter()
        matcher.match(hyps)
        times.append(time.perf_counter() - t0)
    return 1000.0 * float(np.median(times))


def _items(sentences, voices, in_domain, seed, options):
    from binaural_ssl.lab.sim.tts import corpus_audio

    items = []
    for k, (text, voice, mono, rate) in enumerate(corpus_audio(sentences, voices,
                                                               skip_missing=True)):
        items.append((text, voice, in_domain, mono, rate, seed + k, options))
    return items


def _run(items, domain, denoise, jobs):
    if jobs <= 1:
        _init_worker(domain, denoise)
        return [_run_item(item) for item in items]
    with multiprocessing.get_context('fork').Pool(
            jobs, initializer=_init_worker, initargs=(domain, denoise)) as pool:
        return pool.map(_run_item, items, chunksize=2)


def _print_rejection(records_calib: list[dict], records: list[dict]) -> None:
    """Print each system's rejection: calibrated on the train voices, measured on eval."""
    for system, key, engine in (('DOCKS 10-best + phones', 'docks10p', 'pocketsphinx'),
                                ('DOCKS 10-best + Sp-FSG', 'docks_fsg', 'pocketsphinx'),
                                ('Wh + DOCKS 10-best', 'wh_docks10', 'whisper'),
                                ('Wh + DOCKS 10-best + phones', 'wh_docks10p', 'whisper'),
                                ('Wh + DOCKS 10-best + Sp-FSG', 'wh_docks_fsg', 'whisper')):
        combine = key in GRAMMAR_KEYS
        default_d, default_g, default_m = astuple(calibrated(engine, combine, GAP_RULE[combine]))
        print(f'\nRejection ({system}; both conditions pooled; FRR(ok) counts only in-domain '
              'utterances matched correctly)')
        evidence = rendering_evidence(records_calib, key)
        settings = [('phoneme distance only', (*calibrate(evidence, use_gap=False), None)),
                    ('distance + verification gap', (*calibrate(evidence), None))]
        if key == 'docks_fsg':
            settings.append(('distance + gap + N-best margin', calibrate_with_margin(
                evidence, rendering_margins(records_calib))))
        for label, (max_d, min_g, min_m) in settings:
            gap_text = ('' if min_g is None else ', min gap none (every gap passes)'
                        if min_g <= -1e6 else f', min gap {min_g:.2f}')
            margin_text = '' if min_m is None else f', min margin {min_m:.2f}'
            _print_setting(f'{label}: calibrated max distance {max_d:.4f}{gap_text}'
                           f'{margin_text}', lambda rs: rejection_rates(
                               rs, max_d, min_g, key, min_margin=min_m),
                           records_calib, records)
        if key == 'wh_docks10p':
            _print_whisper_margin_rejection(records_calib, records, (default_d, default_m))
            continue
        if default_m is not None and key not in MARGIN_KEYS:
            # Whisper's margin is recorded for the default system's sentence only.
            print(f'package defaults of {engine}: not measured for this system (its N-best '
                  'margin is recorded for "Wh + DOCKS 10-best + phones" only)')
            continue
        far_d, frr_d, frr_ok_d = rejection_rates(records, default_d, default_g, key,
                                                 min_margin=default_m)
        gap_text = '' if default_g is None else f', min gap {default_g:.2f}'
        margin_text = '' if default_m is None else f', min margin {default_m:.2f}'
        print(f'package defaults of {engine} (max distance {default_d:.4f}{gap_text}'
              f'{margin_text}) on eval voices: FAR {far_d:.1f} %, FRR {frr_d:.1f} %, FRR(ok) '
              f'{frr_ok_d:.1f} %')
        _print_rates_by_condition(records, lambda single: rejection_rates(
            single, default_d, default_g, key, min_margin=default_m))
        rows = CALIBRATION['pocketsphinx'].thresholds
        earlier = [rule for mode, rule in rows if mode and rule != GAP_RULE[True]]
        for rule in earlier if key == 'docks_fsg' else []:
            max_d, min_g, min_m = astuple(rows[True, rule])
            far_d, frr_d, frr_ok_d = rejection_rates(records, max_d, min_g, key, rule,
                                                     min_margin=min_m)
            margin_text = '' if min_m is None else f', min margin {min_m:.2f}'
            print(f'earlier rule (gap_rule={rule!r}, max distance {max_d:.4f}, min gap '
                  f'{min_g:.2f}{margin_text}) on eval voices: FAR {far_d:.1f} %, FRR '
                  f'{frr_d:.1f} %, FRR(ok) {frr_ok_d:.1f} %')


def _print_speed(records: list[dict], domain: list[str]) -> None:
    """Print the chains' real-time factors, DOCKS's match time and the SER per voice."""
    cpu = sum(r['binaural']['chain_cpu_s'] for r in records)
    dur = sum(r['binaural']['audio_s'] for r in records)
    cpu_c = sum(r['clean']['chain_cpu_s'] for r in records)
    dur_c = sum(r['clean']['audio_s'] for r in records)
    print('\nSpeed')
    print(f'chain RTF (binaural: detector + ear + denoise + pocketsphinx 10-best + DOCKS), '
          f'CPU time on one core / audio: {cpu / max(dur, 1e-9):.3f}')
    print(f'chain RTF (clean: denoise + pocketsphinx 10-best + DOCKS): '
          f'{cpu_c / max(dur_c, 1e-9):.3f}')
    for condition, seconds in (('binaural', dur), ('clean', dur_c)):
        whisper = sum(r[condition]['wh_chain_cpu_s'] for r in records)
        loop = sum(r[condition]['verify_cpu_s'] + r[condition]['wh_margin_cpu_s']
                   for r in records)
        print(f'chain RTF with Whisper tiny.en ({condition}: front end + Whisper 10-best + '
              f'DOCKS): {whisper / max(seconds, 1e-9):.3f}; with the phone loop and grammar '
              f'decode and the N-best margin (the default chain): '
              f'{(whisper + loop) / max(seconds, 1e-9):.3f}')
    print(f'DOCKS match of a 10-best list against 1000 sentences: '
          f'{_match_time_ms(domain):.2f} ms (median of 50)')
    for row, key in (('DOCKS 10-best', 'docks10'), ('DOCKS 10-best + phones', 'docks10p'),
                     ('Sp + FSG', 'fsg'), ('Wh + DOCKS 10-best', 'wh_docks10'),
                     ('Wh + DOCKS 10-best + phones', 'wh_docks10p')):
        per_voice = {}
        for r in records:
            if r['in_domain']:
                v = per_voice.setdefault(r['voice'], [0, 0, 0])
                v[0] += 1
                v[1] += r['clean'][key] != r['text']
                v[2] += r['binaural'][key] != r['text']
        print(f'\n{row} SER per eval voice (clean / binaural, %): ' + ', '.join(
            f'{v}: {100 * c / n:.0f} / {100 * b / n:.0f}' for v, (n, c, b) in per_voice.items()))


@one_line_errors('benchmark asr')
def main(argv: list[str] | None = None) -> int:
    """Print the Table I analog; return 0 (1 on a user error)."""
    args = _parser().parse_args(argv)
    from binaural_ssl.domain import parse_domain
    from binaural_ssl.lab.sim import tts

    if args.condition == 'room':
        return room_main(args)
    if args.condition == 'fan':
        from binaural_ssl.lab.benchmarks.asr_fan import fan_main

        return fan_main(args)
    if args.azimuth_deg is None:
        args.azimuth_deg = 45.0
    if args.noise_db is None:
        args.noise_db = 40.0
    full = bool(args.full)
    domain = load_domain()
    ood_all = parse_domain(config_file('out_of_domain.txt').read_text(encoding='utf-8'),
                           source='config/out_of_domain.txt')
    n_sent = args.sentences or (len(domain) if full else 24)
    n_ood = args.ood or (len(ood_all) if full else 10)
    eval_voices = (args.eval_voices.split(',') if args.eval_voices else list(tts.EVAL_VOICES))
    calib_voices = (args.calib_voices.split(',') if args.calib_voices else
                    list(tts.TRAIN_VOICES if full else tts.TRAIN_VOICES[1:3]))
    rng = np.random.default_rng(args.seed)
    # Evaluation sentences spread over the whole domain; calibration uses other sentences.
    order = rng.permutation(len(domain))
    eval_sentences = [domain[i] for i in sorted(order[:n_sent])]
    calib_pool = [domain[i] for i in sorted(order[n_sent:])] or eval_sentences
    calib_sentences = calib_pool[:max(8, n_sent // 2)]
    ood_order = rng.permutation(len(ood_all))
    ood_eval = [ood_all[i] for i in sorted(ood_order[:n_ood])]
    ood_calib = [ood_all[i] for i in sorted(ood_order[n_ood:])] or ood_eval
    options = {'azimuth_deg': args.azimuth_deg, 'speech_db': args.speech_db,
               'noise_db': args.noise_db}
    print(f'# binaural-ssl benchmark asr ({"full" if full else "quick"}): '
          f'{len(eval_sentences)} in-domain + {len(ood_eval)} out-of-domain sentences x '
          f'{len(eval_voices)} eval voices ({", ".join(eval_voices)}); calibration on '
          f'{", ".join(calib_voices)}', flush=True)
    print(f'# binaural: KEMAR free field, azimuth {args.azimuth_deg:g} deg, speech '
          f'{args.speech_db:g} dB SPL, fan ego noise {args.noise_db:g} dB SPL, louder ear, '
          f'{"no denoise" if args.no_denoise else "spectral subtraction"}', flush=True)
    t0 = time.time()
    calib_items = (_items(calib_sentences, calib_voices, True, 10000, options)
                   + _items(ood_calib, calib_voices, False, 20000, options))
    eval_items = (_items(eval_sentences, eval_voices, True, 30000, options)
                  + _items(ood_eval, eval_voices, False, 40000, options))
    records_calib = _run(calib_items, domain, not args.no_denoise, args.jobs)
    records = _run(eval_items, domain, not args.no_denoise, args.jobs)
    elapsed = time.time() - t0

    n_in = sum(r['in_domain'] for r in records)
    n_ood = len(records) - n_in
    print(f'\nTABLE I analog: {n_in} in-domain utterances per condition (WER / SER in %)')
    print(f'| {"System":27s} | {"clean WER":>9s} | {"clean SER":>9s} | {"binaural WER":>12s} '
          f'| {"binaural SER":>12s} |')
    print(f'|{"-" * 29}|{"-" * 11}|{"-" * 11}|{"-" * 14}|{"-" * 14}|')
    tables = {c: _table(records, c) for c in CONDITIONS}
    for row in TABLE_ROWS:
        (cw, cs), (bw, bs) = tables['clean'][row], tables['binaural'][row]
        print(f'| {row:27s} | {cw:9.2f} | {cs:9.2f} | {bw:12.2f} | {bs:12.2f} |')
    missed = sum(not r['binaural']['detected'] for r in records)
    print(f'binaural utterances not detected: {missed} of {len(records)}')

    _print_rejection(records_calib, records)
    _print_speed(records, domain)
    print(f'wall time {elapsed:.0f} s with {args.jobs} job(s)')
    if args.json:
        Path(args.json).write_text(json.dumps({'eval': records, 'calibration': records_calib},
                                              indent=1), encoding='utf-8')
    return 0


# --- The closed-loop demo's condition, in-process (``--condition room``) ---------------------

def room_material(*, split: str = 'eval', n_ood: int | None = 8, ood_voice: str = 'flite_rms',
                  ood_offset: int = 0) -> list[tuple[str, str, bool, np.ndarray, int]]:
    """
    Return ``(text, voice, in_domain, mono, rate)`` items of the room condition.

    In-domain: the shipped utterances of ``split`` (``tts.shipped_utterances``); out of
    domain: ``n_ood`` (None: all) sentences of ``config/out_of_domain.txt`` from ``ood_offset``
    on, synthesized with ``ood_voice`` (cached under .cache/tts).
    """
    from binaural_ssl.domain import parse_domain
    from binaural_ssl.lab.sim import tts

    items = []
    for utterance in tts.shipped_utterances():
        if utterance.split == split:
            mono, rate = tts.load_utterance(utterance)
            items.append((utterance.text, utterance.voice, True, mono, rate))
    ood = parse_domain(config_file('out_of_domain.txt').read_text(encoding='utf-8'),
                       source='config/out_of_domain.txt')
    for text in ood[ood_offset:None if n_ood is None else ood_offset + n_ood]:
        mono, rate = tts.synthesize(text, voice=ood_voice)
        items.append((text, ood_voice, False, mono, rate))
    return items


def room_records(items, *, pipeline, seed: int = 2018, repeats: int = 1,
                 azimuth_deg: float = ROOM_DEFAULTS['azimuth_deg'],
                 rt60_s: float = ROOM_DEFAULTS['rt60_s'],
                 speech_db: float = ROOM_DEFAULTS['speech_db'],
                 noise_db: float = ROOM_DEFAULTS['noise_db']) -> list[dict]:
    """
    Render every item in the room and recognize it with ``pipeline`` (a ``SpeechPipeline``).

    Each item is rendered ``repeats`` times (other room tail and fan noise per seed) with the
    KEMAR head at ``azimuth_deg`` in a ``RoomConfig(rt60_s)`` room, cut by the utterance
    detector (first to last detected utterance) and recognized. Returns one dict per
    rendering: text, voice, in_domain, detected and the ``RecognitionResult.to_dict()``.
    """
    from binaural_ssl.audio import resample
    from binaural_ssl.lab.sim.render import render_source
    from binaural_ssl.lab.sim.room import RoomConfig
    from binaural_ssl.speech.detector import detect_utterances

    room = RoomConfig(rt60_s=rt60_s)
    pad = np.zeros(int(PAD_S * 16000), np.float32)
    records = []
    for k, (text, voice, in_domain, mono, rate) in enumerate(items):
        mono16 = resample(np.asarray(mono, np.float32), from_rate_hz=rate, to_rate_hz=16000)
        for rep in range(repeats):
            rng = np.random.default_rng(seed + 1000 * rep + k)
            binaural = render_source(np.concatenate([pad, mono16, pad]), source_rate_hz=16000,
                                     azimuth_deg=azimuth_deg, room=room,
                                     speech_db_spl=speech_db, ego_noise_db_spl=noise_db,
                                     rng=rng)
            utterances = detect_utterances(binaural, sample_rate_hz=16000)
            record = {'text': text, 'voice': voice, 'in_domain': in_domain, 'repeat': rep,
                      'detected': bool(utterances), 'result': None}
            if utterances:
                start = int(round(utterances[0].start_s * 16000))
                end = int(round(utterances[-1].end_s * 16000))
                result = pipeline.recognize(binaural[start:end],
                                            start_s=utterances[0].start_s,
                                            end_s=utterances[-1].end_s,
                                            noise_floor=utterances[0].noise_floor)
                record['result'] = result.to_dict()
            records.append(record)
    return records


def room_summary(records: list[dict]) -> dict[str, float]:
    """
    Return the room figures in % of the renderings.

    ``ser``: in-domain utterances not recognized as their sentence (rejections count as
    errors); ``accept``: in-domain accepted; ``correct``: in-domain accepted and right;
    ``wrong_accept``: in-domain accepted but wrong; ``candidate_ser``: closest sentence wrong
    (no rejection); ``far``: out-of-domain accepted.
    """
    ind = [r for r in records if r['in_domain']]
    ood = [r for r in records if not r['in_domain']]

    def said(r):
        return r['result']['sentence'] if r['result'] else None

    def candidate(r):
        return r['result']['candidate'] if r['result'] else None

    n_in, n_ood = max(len(ind), 1), max(len(ood), 1)
    correct = sum(said(r) == r['text'] for r in ind)
    accepted = sum(said(r) is not None for r in ind)
    return {'n_in': len(ind), 'n_ood': len(ood),
            'ser': 100.0 * (len(ind) - correct) / n_in,
            'accept': 100.0 * accepted / n_in,
            'correct': 100.0 * correct / n_in,
            'wrong_accept': 100.0 * (accepted - correct) / n_in,
            'candidate_ser': 100.0 * sum(candidate(r) != r['text'] for r in ind) / n_in,
            'far': 100.0 * sum(said(r) is not None for r in ood) / n_ood}


def print_room_summary(label: str, summary: dict[str, float]) -> None:
    """Print one line of room figures."""
    print(f'{label}: SER {summary["ser"]:.1f} % of {summary["n_in"]} in-domain '
          f'(accepted {summary["accept"]:.1f} %, accepted right {summary["correct"]:.1f} %, '
          f'accepted wrong {summary["wrong_accept"]:.1f} %, closest-sentence SER '
          f'{summary["candidate_ser"]:.1f} %); FAR {summary["far"]:.1f} % of '
          f'{summary["n_ood"]} out-of-domain', flush=True)


def room_decisions(records: list[dict], *, pipeline, **overrides) -> list[dict]:
    """
    Return ``records`` re-decided by ``pipeline.decide(**overrides)`` from their decodes.

    ``overrides``: ``grammar_hypothesis`` and ``thresholds`` (``SpeechPipeline.decide``).

    The records must come from a pipeline that ran the grammar decode (the phone loop or the
    grammar hypothesis on) and the margin test, so that every rendering has its N-best,
    grammar sentence, segment gaps and N-best margin; the gap is scored by the rule of the
    decision's mode (``GAP_RULE``).
    """
    rule = GAP_RULE[overrides.get('grammar_hypothesis', pipeline.config.grammar_hypothesis)]
    out = []
    for r in records:
        res = r['result']
        if res is None:
            out.append(r)
            continue
        decision = pipeline.decide(res['hypotheses'], grammar_sentence=res['grammar_sentence'],
                                   gap=record_gap(res['segment_gaps'], rule),
                                   phones=res.get('phones', '').split(),
                                   margin=res.get('nbest_margin'), **overrides)
        out.append({**r, 'result': {**res, 'candidate': decision.candidate,
                                    'sentence': decision.candidate if decision.accepted
                                    else None}})
    return out


def room_calibrate(records: list[dict], *, pipeline, grammar_hypothesis: bool,
                   max_frr: float = 100.0 * MAX_FRR) -> tuple[float, float]:
    """
    Return ``(max distance, min gap)`` of ``calibrate`` on room records (``room_records``).

    Each detected rendering is re-decided by ``pipeline.decide`` without rejection; its chosen
    sentence, that sentence's distance and the verification gap (scored by the mode's rule,
    ``GAP_RULE``) are the evidence.
    """
    from binaural_ssl.speech.pipeline import grammar_path_fails

    rule = GAP_RULE[grammar_hypothesis]
    evidence = []
    for r in records:
        if r['result'] is None:
            continue
        res = r['result']
        gap = record_gap(res['segment_gaps'], rule)
        probe = pipeline.decide(res['hypotheses'], grammar_sentence=res['grammar_sentence'],
                                gap=gap, grammar_hypothesis=grammar_hypothesis,
                                thresholds=NO_REJECTION, phones=res.get('phones', '').split())
        fails = grammar_path_fails(grammar_hypothesis,
                                   pipeline.is_domain_sentence(res['grammar_sentence']))
        evidence.append(Evidence(r['in_domain'], probe.candidate == r['text'],
                                 1.0 if probe.normalized_distance is None
                                 else probe.normalized_distance,
                                 FAILED if fails else gap))
    return calibrate(evidence, max_frr=max_frr)


def free_as_room_records(records: list[dict], *, engine: str = 'pocketsphinx') -> list[dict]:
    """
    Return the free-field benchmark records (both conditions) in the room-record format.

    The hypotheses are ``engine``'s N-best (``'whisper'``: the record's ``wh_nbest``). The
    grammar sentence is the record's ``docks_fsg`` when the grammar decode was complete and
    ``''`` (partial) otherwise, which ``SpeechPipeline.decide`` treats the same way.
    """
    nbest_key = NBEST_KEYS[engine]
    out = []
    for r in records:
        for condition in CONDITIONS:
            c = r[condition]
            result = None
            if c['detected']:
                result = {'hypotheses': c[nbest_key], 'phones': ' '.join(c['phones']),
                          'grammar_sentence': c['docks_fsg'] if c['grammar_complete'] else '',
                          'verification_gap': c['gap'], 'segment_gaps': c['segment_gaps'],
                          'sentence': None, 'candidate': None}
            out.append({'text': r['text'], 'voice': r['voice'], 'in_domain': r['in_domain'],
                        'detected': c['detected'], 'result': result})
    return out


def room_main(args: argparse.Namespace) -> int:
    """Measure the closed-loop demo's condition (``--condition room``); return 0."""
    from binaural_ssl.speech.pipeline import SpeechConfig, SpeechPipeline

    options = {'azimuth_deg': args.azimuth_deg if args.azimuth_deg is not None
               else ROOM_DEFAULTS['azimuth_deg'],
               'rt60_s': args.rt60[0] if args.rt60 else ROOM_DEFAULTS['rt60_s'],
               'speech_db': args.speech_db,
               'noise_db': args.noise_db if args.noise_db is not None
               else ROOM_DEFAULTS['noise_db']}
    n_ood = args.ood or 8
    print(f'# binaural-ssl benchmark asr --condition room: KEMAR in a room RT60 '
          f'{options["rt60_s"]:g} s, azimuth {options["azimuth_deg"]:g} deg, speech '
          f'{options["speech_db"]:g} dB SPL, fan {options["noise_db"]:g} dB SPL, '
          f'{args.repeats} rendering(s) per utterance; eval: shipped eval utterances + '
          f'the first {n_ood} out-of-domain sentences (flite_rms); calibration: shipped train '
          f'utterances + the other out-of-domain sentences (flite_awb)', flush=True)
    free_records = []    # read first: a bad file fails before minutes of rendering
    if args.pool_free:
        try:
            free = json.loads(Path(args.pool_free).read_text(encoding='utf-8'))
            free_records = free_as_room_records(free['calibration'], engine=args.engine)
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise DataFormatError(f'{args.pool_free}: not a benchmark asr --json file '
                                  f'({exc})') from None
    t0 = time.time()
    # One decode pass with every piece of evidence; the decision rules are applied after
    # (gaps re-scored from segment_gaps by each mode's rule; the stored verification_gap stays
    # per frame, as in earlier --json files).
    # The margin is computed where a pipeline tests it, for the engine's default mode (the
    # one whose defaults test it: pocketsphinx's grammar path, Whisper's pure-DOCKS sentence);
    # the decisions below choose their own tests. The phone loop runs the grammar decode in
    # either mode, so every record has the grammar sentence.
    mode = default_mode(args.engine)
    pipeline = SpeechPipeline(load_domain(), SpeechConfig(
        denoise=_denoise(not args.no_denoise), grammar_hypothesis=mode, reject_threshold=1.0,
        min_gap=None, gap_rule='per_frame', decode_grammar=True,
        min_margin=calibrated(args.engine, mode, GAP_RULE[mode]).min_margin),
        engine=args.engine)
    evaluation = room_records(room_material(split='eval', n_ood=n_ood), pipeline=pipeline,
                              seed=args.seed, repeats=args.repeats, **options)
    calibration = room_records(room_material(split='train', n_ood=None, ood_offset=n_ood,
                                             ood_voice='flite_awb'),
                               pipeline=pipeline, seed=args.seed + 500, repeats=args.repeats,
                               **options)
    pooled = calibration + free_records
    # The room calibration fits distance and gap only (``room_calibrate``): no margin test.
    for label, combine in (('pure DOCKS (10-best + phone loop)', False),
                           ('DOCKS + Sp-HMM + FSG (grammar sentence as hypothesis)', True)):
        defaults = calibrated(args.engine, combine, GAP_RULE[combine])
        default_d, default_g, default_m = astuple(defaults)
        print(f'\n{label}, {args.engine}')
        for what, records in (('eval', evaluation), ('train', calibration)):
            print_room_summary(f'  {what}, no rejection', room_summary(room_decisions(
                records, pipeline=pipeline, grammar_hypothesis=combine,
                thresholds=NO_REJECTION)))
            gap_text = '' if default_g is None else f', gap {default_g:.2f}'
            margin_text = '' if default_m is None else f', margin {default_m:.2f}'
            print_room_summary(f'  {what}, package defaults (distance {default_d:.4f}'
                               f'{gap_text}{margin_text})', room_summary(room_decisions(
                                   records, pipeline=pipeline, grammar_hypothesis=combine,
                                   thresholds=defaults)))
        for what, train in (('room train', calibration), ('room + free-field train', pooled)):
            if what != 'room train' and not args.pool_free:
                continue
            max_d, min_g = room_calibrate(train, pipeline=pipeline, grammar_hypothesis=combine)
            print_room_summary(f'  eval, calibrated on {what} (distance {max_d:.3f}, gap '
                               f'{min_g:.2f})', room_summary(room_decisions(
                                   evaluation, pipeline=pipeline, grammar_hypothesis=combine,
                                   thresholds=Thresholds(max_d, min_g))))
    if args.json:
        Path(args.json).write_text(json.dumps({'eval': evaluation, 'calibration': calibration},
                                              indent=1), encoding='utf-8')
    print(f'wall time {time.time() - t0:.0f} s')
    return 0


if __name__ == '__main__':
    sys.exit(main())
