"""
Speech latency in the loop: from the true end of speech to ``/asr/sentence``, and where it goes.

Prints measured figures (a script, not a test):

1. ``live``: the demo's five nodes over DDS (virtual room, SSL, head controller in listen mode,
   mock neck, ASR bridge; ``binaural_ssl.lab.demo``), a talker saying distinct domain
   sentences in the evaluation voices from several loudspeakers. Per utterance: the true end
   of speech (the room's ``/scene/utterance`` + the dry source's last 10 ms frame within 40 dB
   of its loudest; one 64 ms chunk of resolution), the detector's end (``detected_at`` of the
   ``/asr/result``), the start and end of recognition and the receipt of the result (published
   with ``/asr/sentence``). Split: ``detection`` (true end -> detector end), ``queue``
   (-> recognition start), the pipeline's stages (``stages_s``: front end, Whisper encode and
   beam or pocketsphinx's decode, phone loop, margin, DOCKS), ``publish`` (recognition end ->
   receipt). p50 / p95 / max of each, and the CPU of every process while the talker speaks.
   The playlist (``playlist``) holds prefix-sharing sentences (``PREFIX_PAIRS``: "turn left" /
   "turn left again", added to the package domain for the run), half of the long ones spoken
   with a hesitation where the short one ends, domain sentences with a hesitation inside them,
   out-of-domain sentences and out-of-domain speech that goes on after a pause from a whole
   domain sentence ("hello robot | how are you"). One loop per ``--early-end`` pause (the
   bridge's ``early_end_pause_s``; 0 = the long pause only), each with: the utterances ended
   early and how many of them were wrong (a sentence not the one said, or any out-of-domain
   utterance committed), sentence accuracy and FAR with Wilson 95 % intervals, and the
   recognizer's CPU seconds against the first loop's (and per utterance).
2. ``load``: the same kind of material rendered once into a rosbag2 file, replayed by
   ``bag_player`` at ``--rates`` (default 2 and 4 x real time) into ``ssl_node`` and
   ``asr_bridge_node`` (with the largest ``--early-end``). Per rate: utterances played, the
   bridge's detected utterances, and its records: accepted, rejected, dropped (each says why)
   and detected utterances with no record (silent loss; must be 0).
3. ``replay``: the loop's playlist in every evaluation voice (90 utterances; ``--quick``: one
   voice), rendered once in the demo's condition (KEMAR, talker at 50 deg, RT60 0.3 s, fan
   45 dB SPL, 1.5 s between sentences) and streamed in 64 ms chunks through the bridge's
   detector and ``speech.endpoint.Endpointer`` in this process, one recognition at a time on
   the audio clock (each takes what it measured), for each ``--early-end`` in lockstep (chunk
   by chunk, so that all share the machine's load): more utterances than the loop, no DDS,
   for the wrong early ends. Figures as the loop's, the recognizer's
   busy seconds as its CPU.

``--whisper-model DIR`` runs another CTranslate2 Whisper model folder (the bridge's
``whisper_model_path``) in all three parts, on tiny.en's thresholds.
"""

import argparse
from dataclasses import dataclass
import json
import math
import os
from pathlib import Path
import sys
import threading
import time

from binaural_ssl.errors import ParameterError
from binaural_ssl.lab.benchmarks import one_line_errors
from binaural_ssl.lab.demo.run import RECOGNIZER
from binaural_ssl.speech.engines import ENGINES
import numpy as np

STAGES = ('front_end', 'encode', 'beam', 'decode', 'phone_loop', 'verification', 'margin',
          'docks')
"""The pipeline's stages (``RecognitionResult.stages_s``) in the order they run."""
SPLIT = ('detection', 'queue', *STAGES, 'publish')
SPEECH_FLOOR_DB = 40.0
"""A frame is speech when within this many dB of the source's loudest 10 ms frame."""
FULL_SEQUENCE = (6, 2, 10, 4, 8)
QUICK_SEQUENCE = (8, 2)
LIVE_START_DELAY_S = 25.0
"""Fan noise before the live loop's first sentence (s), while the recognizer loads."""
HESITATE = ' | '
"""A hesitation in a playlist text (``lab.sim.tts.HESITATION``)."""
PREFIX_PAIRS = (
    ('go to the kitchen', 'and wait'), ('follow me', 'to the kitchen'), ('turn left', 'again'),
    ('pick up the red cup', 'on the table'), ('look at me', 'please'),
    ('go to the office', 'and wait'), ('come here', 'and sit down'), ('turn right', 'again'),
    ('bring me the blue book', 'from the shelf'), ('find the green ball', 'under the sofa'))
"""Domain sentences and what a longer sentence, added to the domain, says after them; the
second half's long sentences are spoken with a hesitation where the short one ends."""
HESITANT_IN_DOMAIN = ('bring me | the red cup', 'show me the | yellow box',
                      'where is | the ball', 'put the cup | on the table')
"""Domain sentences spoken with a hesitation inside them."""
OUT_OF_DOMAIN = ('turn on the light', 'open the door please', 'hello robot | how are you',
                 'what time is it | in london', 'thank you robot | that was great',
                 'stop moving | the chair')
"""Out-of-domain speech; the last four go on after a pause from a whole domain sentence."""
QUICK_PLAYLIST = ('turn left', 'turn left again', 'come here', 'come here | and sit down',
                  'show me the | yellow box', 'hello robot | how are you')


def speech_end_s(mono: np.ndarray, rate_hz: int) -> float:
    """Return where speech ends in a dry source (s): its last 10 ms frame within 40 dB of peak."""
    hop = max(1, int(rate_hz * 0.01))
    frames = np.asarray(mono, np.float64)[:mono.size // hop * hop].reshape(-1, hop)
    if frames.size == 0:
        return 0.0
    level = 10.0 * np.log10(np.mean(frames ** 2, axis=1) + 1e-20)
    loud = np.flatnonzero(level >= level.max() - SPEECH_FLOOR_DB)
    return float((loud[-1] + 1) * hop / rate_hz)


@dataclass
class Material:
    """The talker's sentences, voices and where each one's speech ends (s after its start)."""

    sentences: list[str]
    voices: list[str]
    speech_end_s: dict


def playlist(*, quick: bool) -> tuple[list[str], list[str]]:
    """Return the live loop's texts (``HESITATE`` marks a pause) and the sentences to add."""
    longer = [f'{short} {rest}' for short, rest in PREFIX_PAIRS]
    if quick:
        return list(QUICK_PLAYLIST), longer
    texts = [text for k, (short, rest) in enumerate(PREFIX_PAIRS)
             for text in (short, f'{short}{HESITATE if k >= len(PREFIX_PAIRS) // 2 else " "}'
                                 f'{rest}')]
    return texts + list(HESITANT_IN_DOMAIN) + list(OUT_OF_DOMAIN), longer


def material(count: int, *, seed: int, texts: list[str] | None = None) -> Material:
    """
    Return the talker's sentences in the evaluation voices, with speech ends.

    ``texts`` (``HESITATE`` marks a pause), or ``count`` distinct domain sentences.
    """
    from binaural_ssl.domain import load_domain, normalize_sentence
    from binaural_ssl.lab.sim import tts
    from binaural_ssl.lab.virtual_room_node import synthesize_sources

    if texts is None:
        domain = load_domain()
        rng = np.random.default_rng(seed)
        texts = [domain[int(i)] for i in rng.permutation(len(domain))[:count]]
    voices = list(tts.EVAL_VOICES)
    sources = synthesize_sources(texts, voices)
    return Material(list(texts), voices, {normalize_sentence(t): speech_end_s(s.mono, s.rate_hz)
                                          for t, s in zip(texts, sources)})


def write_domain(path: Path, extra: list[str]) -> Path:
    """Write the package domain plus ``extra`` sentences to ``path``; return it."""
    from binaural_ssl.domain import load_domain

    path.write_text('\n'.join([*load_domain(), *extra]) + '\n', encoding='utf-8')
    return path


def engine_label(engine: str, whisper_model: str) -> str:
    """Return an engine's name in the report: ``whisper`` or ``whisper-FOLDER`` of its model."""
    return f'{engine}-{Path(whisper_model).name}' if engine == 'whisper' and whisper_model \
        else engine


def split_latency(start_s: float, speech_end_after_s: float, receipt_s: float,
                  result: dict) -> dict:
    """
    Return one utterance's latency split (s); all times on the demo's clock.

    ``start_s`` is the ``/scene/utterance`` receipt, ``speech_end_after_s`` where the speech
    ends after it, ``receipt_s`` the ``/asr/result`` receipt and ``result`` its JSON (with
    ``detected_at``, ``recognition_started_at``, ``recognition_finished_at`` and
    ``stages_s``).
    """
    true_end = start_s + speech_end_after_s
    detected = result.get('detected_at')
    started = result.get('recognition_started_at')
    finished = result.get('recognition_finished_at')
    row = {'end_to_result': receipt_s - true_end, 'early': bool(result.get('early'))}
    if None not in (detected, started, finished):
        row.update(detection=detected - true_end, queue=started - detected,
                   recognition=receipt_s - detected, publish=receipt_s - finished)
    for stage, seconds in (result.get('stages_s') or {}).items():
        row[stage] = float(seconds)
    return row


def live_rows(timeline, speech_ends: dict, domain: set | None = None) -> list[dict]:
    """
    Return the latency split of every utterance answered by an accepted or rejected result.

    ``domain`` (normalised sentences) tells in-domain utterances from the others
    (``in_domain``; None: all in the domain); ``early`` says that an early end answered it.
    """
    from binaural_ssl.lab.demo.timeline import summarize

    summaries = summarize(timeline, end_s=math.inf)
    rows = []
    for s in summaries:
        head = {'sentence': s.true_sentence, 'status': s.status,
                'in_domain': domain is None or s.true_sentence in domain}
        pair = next(((t, r) for t, r in timeline.asr if t == s.answer_s), None)
        if pair is None or s.true_sentence not in speech_ends:
            rows.append(head)
            continue
        receipt, result = pair
        rows.append({**head, 'correct': s.correct,
                     **split_latency(s.start_s, speech_ends[s.true_sentence], receipt,
                                     result)})
    return rows


def outcome_figures(rows: list[dict]) -> dict:
    """
    Return accuracy, FAR and the early ends of a loop's rows, shares with Wilson intervals.

    An early end is wrong when its sentence is not the one said, or when the utterance was out
    of the domain (it was accepted, a false accept).
    """
    from binaural_ssl.lab.stats import share_interval

    inside = [r for r in rows if r['in_domain']]
    outside = [r for r in rows if not r['in_domain']]
    right = sum(1 for r in inside if r.get('correct'))
    accepted_out = sum(1 for r in outside if r.get('status') == 'accepted')
    early = [r for r in rows if r.get('early')]
    wrong = sum(1 for r in early if not (r['in_domain'] and r.get('correct')))
    return {'in_domain': len(inside), 'right': right,
            'accuracy': (right / len(inside) if inside else math.nan,
                         *share_interval(right, len(inside))),
            'out_of_domain': len(outside), 'false_accepts': accepted_out,
            'far': (accepted_out / len(outside) if outside else math.nan,
                    *share_interval(accepted_out, len(outside))),
            'early': len(early), 'wrong_early': wrong,
            'wrong_early_share': (wrong / len(rows) if rows else math.nan,
                                  *share_interval(wrong, len(rows)))}


def percentiles(values) -> tuple[float, float, float, int]:
    """Return p50, p95, max and the count of ``values`` (NaN when empty)."""
    values = np.asarray([v for v in values if v is not None and math.isfinite(v)])
    if values.size == 0:
        return math.nan, math.nan, math.nan, 0
    return (float(np.percentile(values, 50)), float(np.percentile(values, 95)),
            float(values.max()), int(values.size))


def print_live(rows: list[dict], cpu: dict, *, engine: str, early_end_s: float = 0.0,
               base_cpu_s: float | None = None) -> None:
    """Print the split (p50 / p95 / max), the outcomes, the early ends and the CPU."""
    answered = [r for r in rows if 'end_to_result' in r]
    pause = f'early end after {early_end_s:g} s' if early_end_s else 'the long pause only'
    print(f'\nlive loop, {engine}, {pause}: {len(rows)} utterances, {len(answered)} answered '
          f'({sum(1 for r in rows if r.get("correct"))} right); seconds, p50 / p95 / max')
    for key in ('end_to_result', 'recognition', *SPLIT):
        p50, p95, top, n = percentiles(r.get(key) for r in answered)
        if n:
            label = {'end_to_result': 'true end of speech -> /asr/sentence',
                     'recognition': 'detector end -> /asr/sentence (recognition alone)'}.get(
                         key, f'  {key}')
            print(f'  {label:52s} {p50:6.3f} / {p95:6.3f} / {top:6.3f}  (n={n})')
    figures = outcome_figures(rows)
    share = '{:.0%} [{:.0%}, {:.0%}]'.format
    print(f'  sentence accuracy {figures["right"]} / {figures["in_domain"]} '
          f'{share(*figures["accuracy"])}, FAR {figures["false_accepts"]} / '
          f'{figures["out_of_domain"]} {share(*figures["far"])}; ended early '
          f'{figures["early"]}, wrong early ends {figures["wrong_early"]} / {len(rows)} '
          f'utterances {share(*figures["wrong_early_share"])}')
    recognizer = cpu.get(RECOGNIZER, {}).get('cpu_s')
    if recognizer is not None:
        ratio = '' if not base_cpu_s else f' ({recognizer / base_cpu_s:.2f}x the first loop)'
        print(f'  recognizer CPU {recognizer:.1f} s{ratio}, '
              f'{recognizer / max(1, len(answered)):.2f} s per answered utterance')
    print('  CPU while the talker speaks (% of one core): ' + ', '.join(
        f'{name} {figures["percent"]:.1f}' for name, figures in sorted(cpu.items())))


def run_live(*, engine: str, quick: bool, seed: int, out_dir: Path,
             domain_id: int | None, early_end_s: float = 0.0, whisper_model: str = '') -> dict:
    """
    Run the loop once (the bridge's ``early_end_pause_s``); return its rows and CPU.

    ``whisper_model``: the bridge's ``whisper_model_path`` ('' = the shipped tiny.en).
    """
    from binaural_ssl.domain import load_domain, normalize_sentence
    from binaural_ssl.lab.demo.run import collect_demo, DemoOptions

    sequence = QUICK_SEQUENCE if quick else FULL_SEQUENCE
    texts, longer = playlist(quick=quick)
    per_speaker = math.ceil(len(texts) / len(sequence))
    talk = material(len(texts), seed=seed, texts=texts)
    domain_path = write_domain(out_dir / 'domain.txt', longer)
    name = f'live-{engine_label(engine, whisper_model)}-early-{early_end_s:g}'
    options = DemoOptions(
        out_dir=str(out_dir / name), speaker_sequence=sequence,
        utterances_per_speaker=per_speaker, seed=seed, engine=engine, domain_id=domain_id,
        # The talker waits for the recognizer's model (17 s to load on a busy machine): else
        # the first sentences queue behind its loading and the backlog is what is measured.
        room_params=(('sentences', talk.sentences), ('voices', talk.voices),
                     ('start_delay_s', LIVE_START_DELAY_S)),
        bridge_params=(('domain_path', str(domain_path)),
                       ('early_end_pause_s', float(early_end_s)),
                       ('whisper_model_path', whisper_model)),
        startup_timeout_s=120.0)
    with open(out_dir / f'{name}.log', 'w') as log:
        result = collect_demo(options, stream=log, show_status=False)
    if result.failure:
        raise RuntimeError(f'the loop stopped early: {result.failure}')
    domain = {normalize_sentence(s) for s in load_domain(domain_path)}
    rows = live_rows(result.timeline, talk.speech_end_s, domain)
    return {'rows': rows, 'cpu': result.cpu, 'early_end_s': early_end_s}


def replay_scene(*, quick: bool, seed: int) -> tuple[dict, dict]:
    """Return the replay's scene (one dict) and the true end of each text's speech per voice."""
    from binaural_ssl.domain import normalize_sentence
    from binaural_ssl.lab.sim import tts

    texts, _ = playlist(quick=quick)
    voices = tts.EVAL_VOICES[:1] if quick else tts.EVAL_VOICES
    pairs = [(t, v) for t in texts for v in voices]
    pairs = [pairs[int(i)] for i in np.random.default_rng(seed).permutation(len(pairs))]
    ends = {}
    for text, voice in pairs:
        mono, rate = tts.synthesize(text, voice=voice)
        ends[(normalize_sentence(text), voice)] = speech_end_s(mono, rate)
    scene = {'name': 'asr-latency-replay', 'sample_rate_hz': 16000, 'seed': seed,
             'room': {'rt60_s': 0.3}, 'ego_noise_db_spl': 45, 'speech_db_spl': 60,
             'head_yaw_deg': 0, 'tail_s': 2.0,
             'utterances': [{'text': t, 'voice': v, 'pause_s': 1.5, 'azimuth_deg': 50.0}
                            for t, v in pairs]}
    return scene, ends


def replay_stream(audio: np.ndarray, endpoints: list, pipeline, *, chunk: int = 1024,
                  rate_hz: int = 16000) -> list[tuple[list, float]]:
    """
    Stream ``audio`` through each of ``endpoints``, each with one recognizer on the audio clock.

    Return per endpoint the published ``(time_s, where, result)`` and its recognizer's busy
    seconds. An utterance is recognized when its recognizer is free (at once, here) and its
    result arrives after the seconds it took. The endpoints take each chunk in turn, so that
    their recognitions share the machine's load of the moment.
    """
    from binaural_ssl.speech.endpoint import HELD
    from binaural_ssl.speech.worker import QueuedUtterance, recognize_item

    states = [{'busy_until': 0.0, 'busy_s': 0.0, 'inflight': [], 'published': []}
              for _ in endpoints]

    def deliver(endpoint, state, until_s: float) -> None:
        for done in sorted((d for d in state['inflight'] if d[0] <= until_s),
                           key=lambda d: d[0]):
            state['inflight'].remove(done)
            state['published'].extend((done[0], where, r)
                                      for where, r in endpoint.settle(done[1]))

    for k in range(0, audio.shape[0], chunk):
        now = min(k + chunk, audio.shape[0]) / rate_hz
        for endpoint, state in zip(endpoints, states):
            deliver(endpoint, state, now)
            utterances, ready = endpoint.push(audio[k:k + chunk], anchor_s=0.0,
                                              idle=not state['inflight'])
            state['published'].extend((now, where, r) for where, r in ready)
            for u in utterances:
                if u.kind == HELD:
                    continue
                result = recognize_item(pipeline, QueuedUtterance(
                    u.audio, u.start_s, u.end_s, None, u.noise_floor, None, u.kind),
                    channel='louder')
                took = result['recognition_finished_at'] - result['recognition_started_at']
                state['busy_until'] = max(now, state['busy_until']) + took
                state['busy_s'] += took
                state['inflight'].append((state['busy_until'], result))
    for endpoint, state in zip(endpoints, states):
        deliver(endpoint, state, math.inf)
    return [(state['published'], state['busy_s']) for state in states]


def replay_rows(published: list, segments: list, ends: dict, domain: set,
                rule=None) -> list[dict]:
    """
    Return a row per segment (as ``live_rows``): its answer, latency and early end.

    ``would_end_early``: the answer is its pause snapshot's recognition, which ``rule`` (an
    ``EarlyCommitRule``) finds safe: it would have ended early had it been in before the long
    pause (on a faster machine).
    """
    from binaural_ssl.domain import normalize_sentence
    from binaural_ssl.speech.endpoint import PARTIAL

    answers: dict[int, list] = {}
    for t, where, r in published:
        if where == PARTIAL:
            continue
        overlaps = [min(r['end_s'], g.end_s) - max(r['start_s'], g.start_s) for g in segments]
        if max(overlaps) > 0:
            answers.setdefault(int(np.argmax(overlaps)), []).append((t, r))
    rows = []
    for k, g in enumerate(segments):
        text = normalize_sentence(g.text)
        row = {'sentence': text, 'in_domain': text in domain, 'status': 'none'}
        pool = answers.get(k, [])
        if pool:
            t, r = max([a for a in pool if a[1].get('sentence')] or pool,
                       key=lambda a: a[1]['end_s'] - a[1]['start_s'])
            row.update(status=r.get('status') if not r.get('sentence') else 'accepted',
                       correct=r.get('sentence') == text, early=bool(r.get('early')),
                       end_to_result=t - (g.start_s + ends[(text, g.voice)]),
                       would_end_early=bool(r.get('early')) or (
                           rule is not None and r.get('kind') == 'pause'
                           and rule.why_not(r) is None))
        rows.append(row)
    return rows


def run_replay(*, quick: bool, seed: int, out_dir: Path, early_ends: list[float],
               whisper_model: str = '') -> dict:
    """Render the replay once; stream it for each early-end pause; return rows and seconds."""
    from binaural_ssl.domain import load_domain, normalize_sentence
    from binaural_ssl.lab.sim.scene import load_scene, render_scene
    from binaural_ssl.speech.endpoint import EarlyCommitRule, Endpointer
    from binaural_ssl.speech.worker import default_detector_factory, default_pipeline_factory

    scene, ends = replay_scene(quick=quick, seed=seed)
    rendered = render_scene(load_scene(scene))
    _, longer = playlist(quick=quick)
    domain = load_domain(write_domain(out_dir / 'domain.txt', longer))
    pipeline = default_pipeline_factory(domain=domain, sample_rate_hz=16000, channel='louder',
                                        nbest=10, whisper_model_path=whisper_model)
    first = rendered.segments[0]    # loads the models: the bridge's are loaded before it talks
    pipeline.recognize(rendered.audio[int(first.start_s * 16000):int(first.end_s * 16000)])
    endpoints = [Endpointer(default_detector_factory, sample_rate_hz=16000,
                            rule=EarlyCommitRule.for_domain(domain),
                            **({'early_pause_s': pause} if pause else {}))
                 for pause in early_ends]
    report = {}
    for pause, (published, busy_s) in zip(early_ends, replay_stream(rendered.audio, endpoints,
                                                                    pipeline)):
        rows = replay_rows(published, rendered.segments, ends,
                           {normalize_sentence(s) for s in domain},
                           EarlyCommitRule.for_domain(domain))
        report[pause] = {'rows': rows, 'busy_s': busy_s,
                         'held': sum(1 for _, _, r in published if r.get('kind') == 'pause'
                                     and not r.get('early') and r.get('final'))}
    return report


def print_replay(report: dict) -> None:
    """Print each pause's latency, outcomes and recognizer seconds."""
    from binaural_ssl.lab.stats import share_interval

    base = None
    for pause, figures in report.items():
        rows = figures['rows']
        p50, p95, top, n = percentiles(r.get('end_to_result') for r in rows)
        label = f'early end after {pause:g} s' if pause else 'the long pause only'
        print(f'\nreplay, {label}: {len(rows)} utterances; true end of speech -> result '
              f'p50 / p95 / max {p50:.3f} / {p95:.3f} / {top:.3f} s (n={n})')
        outcomes = outcome_figures(rows)
        share = '{:.1%} [{:.1%}, {:.1%}]'.format
        print(f'  sentence accuracy {outcomes["right"]} / {outcomes["in_domain"]} '
              f'{share(*outcomes["accuracy"])}, FAR {outcomes["false_accepts"]} / '
              f'{outcomes["out_of_domain"]} {share(*outcomes["far"])}; ended early '
              f'{outcomes["early"]}, wrong early ends {outcomes["wrong_early"]} / {len(rows)} '
              f'{share(*outcomes["wrong_early_share"])}')
        would = [r for r in rows if r.get('would_end_early')]
        wrong = sum(1 for r in would if not (r['in_domain'] and r.get('correct')))
        outside = sum(1 for r in would if not r['in_domain'])
        print(f'  the rule finds safe to end early {len(would)} (had the recognition been in '
              f'before the long pause), wrong {wrong} / {len(rows)} '
              f'{share(wrong / len(rows), *share_interval(wrong, len(rows)))}, of them out of '
              f'the domain {outside}')
        base = base or figures['busy_s']
        print(f'  answered by the recognition of their pause snapshot at the long pause '
              f'{figures["held"]}; recognizer busy {figures["busy_s"]:.1f} s '
              f'({figures["busy_s"] / base:.2f}x the first)')


def record_bag(path: Path, talk: Material, *, seed: int) -> Path:
    """Render the talker's sentences (loudspeakers in turn, 0.6 s apart) into a rosbag2."""
    from binaural_ssl.lab.bag_record import record_scene

    speakers = FULL_SEQUENCE
    scene = {'name': 'asr-load', 'sample_rate_hz': 16000, 'seed': seed,
             'room': {'rt60_s': 0.3}, 'ego_noise_db_spl': 45, 'speech_db_spl': 60,
             'head_yaw_deg': 0, 'tail_s': 2.0,
             'utterances': [{'text': text, 'voice': talk.voices[k % len(talk.voices)],
                             'pause_s': 0.6, 'loudspeaker': speakers[k % len(speakers)]}
                            for k, text in enumerate(talk.sentences)]}
    if path.exists():
        import shutil

        shutil.rmtree(path) if path.is_dir() else path.unlink()
    record_scene(scene, path)
    return path


class LoadMonitor:
    """Counts what the load run saw: utterances played, results by status, the bridge status."""

    def __init__(self, context) -> None:
        from rclpy.node import Node
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        from std_msgs.msg import String

        self.node = Node('asr_load_monitor', context=context)
        reliable = QoSProfile(depth=200, reliability=ReliabilityPolicy.RELIABLE)
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.lock = threading.Lock()
        self.played, self.results, self.status = 0, [], {}
        self.node.create_subscription(String, '/scene/utterance', self._on_played, reliable)
        self.node.create_subscription(String, '/asr/result', self._on_result, reliable)
        self.node.create_subscription(String, '/asr/status', self._on_status, latched)

    def _on_played(self, msg) -> None:
        with self.lock:
            self.played += 1

    def _on_result(self, msg) -> None:
        with self.lock:
            self.results.append(json.loads(msg.data))

    def _on_status(self, msg) -> None:
        with self.lock:
            self.status = json.loads(msg.data)


def load_counts(played: int, results: list[dict], status: dict) -> dict:
    """Return the load figures: played, detected, records by status, records missing."""
    by_status: dict[str, int] = {}
    reasons: dict[str, int] = {}
    for r in results:
        by_status[r.get('status', '?')] = by_status.get(r.get('status', '?'), 0) + 1
        if r.get('status') == 'dropped':
            reason = str(r.get('reason', '')).split(':')[1].strip() if ':' in str(
                r.get('reason', '')) else str(r.get('reason'))
            reasons[reason] = reasons.get(reason, 0) + 1
    detected = int(status.get('utterances', len(results)))
    return {'played': played, 'detected': detected, 'records': len(results),
            'accepted': by_status.get('accepted', 0), 'rejected': by_status.get('rejected', 0),
            'dropped': by_status.get('dropped', 0), 'drop_reasons': reasons,
            'missing': max(0, detected - len(results))}


def run_load(*, rate: float, quick: bool, seed: int, out_dir: Path,
             domain_id: int | None, early_end_s: float = 0.0, whisper_model: str = '') -> dict:
    """Replay the bag at ``rate`` into ssl_node and asr_bridge_node; return the counts."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor

    from binaural_ssl.lab.demo.run import private_domain_id
    from binaural_ssl.launch import Launcher

    count = 6 if quick else 20
    bag = out_dir / f'load-{count}.mcap'
    if not (bag / 'metadata.yaml').is_file():
        record_bag(bag, material(count, seed=seed), seed=seed)
    domain = domain_id if domain_id is not None else private_domain_id()
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    env.pop('ROS_LOCALHOST_ONLY', None)
    context = Context()
    rclpy.init(context=context, domain_id=domain)
    monitor = LoadMonitor(context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(monitor.node)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    log = open(out_dir / f'load-{rate:g}x.log', 'w', buffering=1)
    launcher = Launcher(env=env, out=log)
    launcher.add_node('ssl_node', required=True)
    launcher.add_node('asr_bridge_node', required=True,
                      params={'early_end_pause_s': float(early_end_s),
                              'whisper_model_path': whisper_model})
    launcher.add_node('bag_player', params={
        'bag': str(bag), 'rate': float(rate), 'wait_for_subscribers': 2,
        'wait_topics': ['/audio/stereo'], 'wait_timeout_s': 120.0})
    try:
        launcher.start()
        player = next(p for p in launcher.processes if p.name == 'bag_player')
        while player.running():
            time.sleep(0.2)
        # The bag has ended: wait until every detected utterance has its record.
        quiet_since = time.monotonic()
        last = -1
        while time.monotonic() - quiet_since < 20.0:
            time.sleep(0.2)
            with monitor.lock:
                figures = load_counts(monitor.played, list(monitor.results),
                                      dict(monitor.status))
            if figures['records'] != last:
                last, quiet_since = figures['records'], time.monotonic()
            if figures['missing'] == 0 and monitor.status and \
                    time.monotonic() - quiet_since > 2.0:
                break
    finally:
        launcher.stop()
        log.close()
        executor.shutdown(timeout_sec=2.0)
        spinner.join(timeout=5.0)
        monitor.node.destroy_node()
        rclpy.try_shutdown(context=context)
    return figures


def print_load(figures: dict, *, rate: float, early_end_s: float = 0.0) -> None:
    """Print one rate's counts."""
    reasons = ', '.join(f'{k}: {v}' for k, v in figures['drop_reasons'].items()) or 'none'
    pause = f', early end after {early_end_s:g} s' if early_end_s else ''
    print(f'\nbag replayed at {rate:g}x real time{pause}: {figures["played"]} utterances played, '
          f'{figures["detected"]} detected by the bridge; records: {figures["accepted"]} '
          f'accepted, {figures["rejected"]} rejected, {figures["dropped"]} dropped '
          f'({reasons}); detected without a record (silent loss): {figures["missing"]}')


@one_line_errors('benchmark asr-latency')
def main(argv: list[str] | None = None) -> int:
    """Run the benchmark (``binaural-ssl benchmark asr-latency [--quick] [--engines ...]``)."""
    parser = argparse.ArgumentParser(prog='binaural-ssl benchmark asr-latency',
                                     description=__doc__.split('\n\n')[0])
    parser.add_argument('--quick', action='store_true',
                        help='6 utterances per loop and a short bag (default: 30 and 20)')
    parser.add_argument('--engines', nargs='+', choices=list(ENGINES), default=['whisper'],
                        help='recognizers to measure in the live loop (default: whisper)')
    parser.add_argument('--parts', nargs='+', choices=('live', 'load', 'replay'),
                        default=['live', 'load'])
    parser.add_argument('--rates', nargs='+', type=float, default=[2.0, 4.0],
                        help='bag replay rates of the load part (x real time)')
    parser.add_argument('--early-end', nargs='+', type=float, default=[0.0, 0.15],
                        help="the bridge's early_end_pause_s of each live loop (s; 0 = the "
                             'long pause only; default: 0 and 0.15)')
    parser.add_argument('--whisper-model', default='', metavar='DIR',
                        help="whisper: another CTranslate2 Whisper model folder, on tiny.en's "
                             'thresholds (default: the shipped tiny.en)')
    parser.add_argument('--seed', type=int, default=7)
    parser.add_argument('--out', type=Path, default=Path('out/benchmarks/asr-latency'))
    parser.add_argument('--domain-id', type=int, default=None)
    args = parser.parse_args(argv)
    for rate in args.rates:
        if not 1.0 <= rate <= 16.0:
            raise ParameterError(f'--rates must be between 1 and 16, got {rate:g}')
    for pause in args.early_end:
        if not (pause == 0 or 0.02 <= pause <= 0.5):
            raise ParameterError(f'--early-end must be 0 or between 0.02 and 0.5, got {pause:g}')
    if args.whisper_model:
        from binaural_ssl.model_files import whisper_model_folder

        whisper_model_folder(args.whisper_model)     # one line now, not from every node
    args.out.mkdir(parents=True, exist_ok=True)
    report = {}
    if 'live' in args.parts:
        for engine in args.engines:
            base_cpu_s = None
            for pause in args.early_end:
                model = args.whisper_model if engine == 'whisper' else ''
                figures = run_live(engine=engine, quick=args.quick, seed=args.seed,
                                   out_dir=args.out, domain_id=args.domain_id,
                                   early_end_s=pause, whisper_model=model)
                label = engine_label(engine, model)
                print_live(figures['rows'], figures['cpu'], engine=label, early_end_s=pause,
                           base_cpu_s=base_cpu_s)
                base_cpu_s = base_cpu_s or figures['cpu'].get(RECOGNIZER, {}).get('cpu_s')
                report[f'live-{label}-early-{pause:g}'] = figures
    if 'load' in args.parts:
        for rate in args.rates:
            figures = run_load(rate=rate, quick=args.quick, seed=args.seed, out_dir=args.out,
                               domain_id=args.domain_id, early_end_s=max(args.early_end),
                               whisper_model=args.whisper_model)
            print_load(figures, rate=rate, early_end_s=max(args.early_end))
            report[f'load-{rate:g}x'] = figures
    if 'replay' in args.parts:
        figures = run_replay(quick=args.quick, seed=args.seed, out_dir=args.out,
                             early_ends=args.early_end, whisper_model=args.whisper_model)
        print_replay(figures)
        report['replay'] = {f'early-{k:g}': v for k, v in figures.items()}
    (args.out / 'report.json').write_text(json.dumps(report, indent=1, default=str))
    print(f'\nwrote {args.out / "report.json"}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
