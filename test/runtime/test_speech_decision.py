"""SpeechPipeline's decision rules (grammar hypothesis, pure DOCKS), calibration, margins."""

from dataclasses import replace
import json

from binaural_ssl.errors import DataFormatError, ParameterError
from binaural_ssl.speech.calibration import (calibrate, calibrate_with_margin, CALIBRATED,
                                             calibrated, CALIBRATION, Evidence, margin_gated,
                                             NO_REJECTION, Thresholds)
from binaural_ssl.speech.docks import DocksMatcher
from binaural_ssl.speech.engines import PathScore
from binaural_ssl.speech.pipeline import (channel_azimuth, grammar_path_fails, SpeechConfig,
                                          SpeechPipeline)
from binaural_ssl.speech.verify import nbest_margin, worst_gap
import numpy as np
import pytest
from speech_test_utils import DOMAIN, FixedEngine


class FixedVerifier:
    """A verifier returning a fixed grammar sentence and ``(gap, frames)`` segments."""

    def __init__(self, sentence, segments):
        self.sentence, self.segments = sentence, tuple(segments)

    def verify(self, mono):
        """Return the fixed verification."""
        from binaural_ssl.speech.verify import Verification

        # The grammar path: the segments' scores (gap x frames), as if the phone loop scored 0.
        path = PathScore(self.sentence, sum(g * n for g, n in self.segments),
                         sum(n for _, n in self.segments))
        return Verification(self.sentence, worst_gap(self.segments, 'per_frame'), (),
                            self.segments, path)


@pytest.fixture(scope='module')
def pipeline():
    """Give a grammar-hypothesis pipeline on the small domain (no real decoding used)."""
    return SpeechPipeline(DOMAIN, engine=FixedEngine(['pick up the bread cup']))


def test_mode_defaults_and_validation():
    """Each mode and gap rule gets its calibrated thresholds; bad words are ParameterErrors."""
    engine = FixedEngine([])

    def config(**settings):
        return SpeechPipeline(DOMAIN, SpeechConfig(**settings), engine=engine).config

    pure = config(grammar_hypothesis=False)
    assert pure.thresholds == CALIBRATION['pocketsphinx'].thresholds[False, 'per_frame'] == (
        Thresholds(0.50, -6.06))
    assert pure.gap_rule == 'per_frame'
    combined = config()
    assert combined.grammar_hypothesis and combined.gap_rule == 'relative'
    assert combined.thresholds == Thresholds(0.8125, -16.36, -17.16)
    assert SpeechPipeline(DOMAIN, engine=engine).verifier is not None
    assert config(gap_rule='per_frame').thresholds == Thresholds(0.80, -6.06)
    mixed = config(gap_rule='per_frame', min_gap=-7.1)
    assert (mixed.reject_threshold, mixed.min_gap) == (0.80, -7.1)
    assert calibrated('pocketsphinx', False, 'relative') is None
    assert config(gap_rule='sqrt_frames').thresholds == Thresholds(0.8125, -29.23, -14.28)
    with pytest.raises(ParameterError, match='no calibrated reject_threshold and min_gap and '
                                             'min_margin for pocketsphinx with grammar_hypothesis'
                                             "=False and gap_rule 'sqrt_frames': give a value"):
        config(grammar_hypothesis=False, gap_rule='sqrt_frames')
    explicit = config(grammar_hypothesis=False, gap_rule='sqrt_frames', min_gap=-30.0,
                      reject_threshold=0.5, min_margin=None)
    assert explicit.min_gap == -30.0 and explicit.reject_threshold == 0.5
    with pytest.raises(ParameterError,
                       match='gap_rule must be one of per_frame, sqrt_frames, relative'):
        SpeechConfig(gap_rule='frames')
    paper = SpeechPipeline(DOMAIN, SpeechConfig(grammar_hypothesis=False, min_gap=None,
                                                phone_hypothesis=False), engine=engine)
    assert paper.verifier is None  # the paper's DOCKS needs no verification decode
    phones = SpeechPipeline(DOMAIN, SpeechConfig(grammar_hypothesis=False, min_gap=None),
                            engine=engine)
    assert phones.verifier is not None  # the phone loop's phones come from it
    with pytest.raises(ParameterError, match='min_gap must be a finite number, None or '
                                             'CALIBRATED'):
        SpeechConfig(min_gap='auto')
    for bad in (1.5, -0.1, float('nan')):
        with pytest.raises(ParameterError, match='reject_threshold must be between 0 and 1'):
            SpeechConfig(reject_threshold=bad)
    with pytest.raises(ParameterError, match="reject_threshold must be a number, got 'low'"):
        SpeechConfig(reject_threshold='low')
    with pytest.raises(ParameterError, match='config must be a SpeechConfig'):
        SpeechPipeline(DOMAIN, {'channel': 'left'}, engine=engine)


def test_an_engine_without_calibration_must_be_given_every_setting():
    """No calibration row: a setting left CALIBRATED is refused in one line; given, it runs."""
    class OwnEngine(FixedEngine):
        calibration = None

    with pytest.raises(ParameterError, match='no calibrated decision mode'):
        SpeechPipeline(DOMAIN, engine=OwnEngine([]))
    with pytest.raises(ParameterError, match='no calibrated reject_threshold and min_gap and '
                                             'min_margin for this engine'):
        SpeechPipeline(DOMAIN, SpeechConfig(grammar_hypothesis=False), engine=OwnEngine([]))
    given = SpeechPipeline(DOMAIN, SpeechConfig(grammar_hypothesis=False, reject_threshold=0.4,
                                                min_gap=None, min_margin=None),
                           engine=OwnEngine([]))
    assert given.config.thresholds == Thresholds(0.4) and CALIBRATED not in vars(
        given.config).values()


def test_grammar_sentence_wins_and_the_nbest_decides_rejection(pipeline):
    """The grammar sentence is chosen; its distance to the N-best is the rejection test."""
    nbest = ['what is on the chair']
    decision = pipeline.decide(nbest, grammar_sentence='the cup is on the chair', gap=20.0,
                               thresholds=NO_REJECTION)
    assert decision.candidate == 'the cup is on the chair' and decision.accepted
    assert decision.docks_candidate == 'what is on the chair'  # pure DOCKS would say this
    assert decision.distance > 0 and 0.0 < decision.normalized_distance < 1.0
    strict = pipeline.decide(nbest, grammar_sentence='the cup is on the chair', gap=20.0,
                             thresholds=Thresholds(0.05))
    assert not strict.accepted and 'phoneme distance' in strict.reason
    low_gap = pipeline.decide(nbest, grammar_sentence='the cup is on the chair', gap=-3.0,
                              thresholds=Thresholds(1.0, 0.0))
    assert not low_gap.accepted and 'score gap' in low_gap.reason
    pure = pipeline.decide(nbest, grammar_sentence='the cup is on the chair', gap=20.0,
                           grammar_hypothesis=False, thresholds=NO_REJECTION)
    assert pure.candidate == 'what is on the chair' and pure.distance == 0


def test_partial_grammar_sentence_fails_verification(pipeline):
    """A grammar search ending mid-sentence is out of domain; without the gap test, DOCKS."""
    decision = pipeline.decide(['turn left'], grammar_sentence='what is on', gap=30.0,
                               thresholds=Thresholds(1.0, 0.0))
    assert not decision.accepted and 'partial sentence' in decision.reason
    assert decision.candidate == 'turn left'
    unverified = pipeline.decide(['turn left'], grammar_sentence='what is on', gap=30.0,
                                 thresholds=NO_REJECTION)
    assert unverified.accepted and unverified.candidate == 'turn left'
    empty = pipeline.decide([], grammar_sentence='', gap=None, thresholds=NO_REJECTION)
    assert not empty.accepted and empty.candidate is None


def test_one_rule_for_a_grammar_path_that_is_no_domain_sentence(pipeline):
    """Only the grammar-hypothesis mode fails a partial path; a decode not run fails too."""
    assert grammar_path_fails(True, False)
    assert not grammar_path_fails(True, True) and not grammar_path_fails(False, False)
    assert pipeline.is_domain_sentence('Turn left.') and not pipeline.is_domain_sentence(None)
    assert not pipeline.is_domain_sentence('what is on')
    not_run = pipeline.decide(['turn left'], grammar_sentence=None, gap=None,
                              thresholds=Thresholds(1.0, 0.0))
    assert not not_run.accepted and 'partial sentence' in not_run.reason
    pure = pipeline.decide(['turn left'], grammar_sentence='what is on', gap=30.0,
                           grammar_hypothesis=False, thresholds=Thresholds(1.0, 0.0))
    assert pure.accepted and pure.candidate == 'turn left'


def test_ssl_policy_without_an_estimate_uses_the_louder_ear(rng):
    """channel_azimuth gives the ssl policy the median plane; recognize still needs one."""
    assert channel_azimuth('ssl', None) == 0.0 and channel_azimuth('ssl', -30.0) == -30.0
    assert channel_azimuth('louder', None) is None
    speech = SpeechPipeline(DOMAIN, SpeechConfig(channel='ssl'),
                            engine=FixedEngine(['turn left']))
    speech.verifier = FixedVerifier('turn left', [(2.4, 25)])
    noise = rng.standard_normal((8000, 2)).astype(np.float32)
    for gains, ear in (((0.2, 0.05), 'left'), ((0.05, 0.2), 'right')):
        audio = noise * np.array(gains, np.float32)
        assert speech.recognize(audio, azimuth_deg=channel_azimuth('ssl', None)).channel == ear
        # An estimate on the other side overrides the levels.
        other = 30.0 if ear == 'right' else -30.0
        assert speech.recognize(audio, azimuth_deg=other).channel != ear
    with pytest.raises(ParameterError, match="'ssl' needs a finite azimuth_deg"):
        speech.recognize(noise, azimuth_deg=None)


def test_recognize_reports_grammar_and_docks_sentences(rng):
    """recognize() puts the grammar sentence first and keeps the general-LM N-best."""
    speech = SpeechPipeline(DOMAIN, engine=FixedEngine(['cup is on the chair']))
    speech.verifier = FixedVerifier('the cup is on the chair', [(2.4, 25)])
    audio = 0.1 * rng.standard_normal((8000, 2)).astype(np.float32)
    row = speech.recognize(audio).to_dict()
    assert row['sentence'] == 'the cup is on the chair' and row['accepted']
    assert row['grammar_sentence'] == 'the cup is on the chair'
    # The default rule scores 2.4 nat/frame over 25 frames as 2.4 * 5.
    assert row['hypotheses'] == ['cup is on the chair'] and row['verification_gap'] == 12.0
    assert row['segment_gaps'] == [[2.4, 25]]
    speech.verifier = FixedVerifier('the cup is on the chair', [((-16.36 - 0.5) / 5, 25)])
    assert speech.recognize(audio).sentence is None


def accepted_by_rule(rules, cases, rng) -> dict:
    """
    Recognize one utterance per case of ``(gap, frames)`` segments under each gap rule.

    Returns ``{(rule, case): accepted}``; checks that the result's gap is the rule's score and
    that a rejection names the rule.
    """
    audio = 0.1 * rng.standard_normal((8000, 2)).astype(np.float32)
    accepted = {}
    for rule in rules:
        speech = SpeechPipeline(DOMAIN, SpeechConfig(gap_rule=rule),
                                engine=FixedEngine(['turn left']))
        for name, segments in cases.items():
            speech.verifier = FixedVerifier('turn left', segments)
            result = speech.recognize(audio)
            accepted[rule, name] = result.accepted
            assert result.verification_gap == pytest.approx(worst_gap(segments, rule))
            assert result.accepted or f'{rule} rule' in result.reason
    return accepted


def test_sqrt_frames_rule_weighs_a_long_bad_word_over_a_short_one(rng):
    """
    The default rule rejects a long, moderately bad word and spares a short, very bad one.

    Per frame, a 5-frame word at -8 nat/frame is the worst and rejects (-8 < -6.06) while a
    60-frame word at -4 passes; by gap x sqrt(frames) the short one scores -8 * sqrt(5) =
    -17.9 (above -29.23, accepted) and the long one -4 * sqrt(60) = -31.0 (rejected).
    """
    short_bad, long_bad = [(-8.0, 5), (-1.0, 60)], [(-4.0, 60), (-1.0, 30)]
    assert worst_gap(short_bad, 'per_frame') == -8.0
    assert worst_gap(short_bad, 'sqrt_frames') == pytest.approx(-8.0 * 5 ** 0.5)
    assert worst_gap(long_bad, 'sqrt_frames') == pytest.approx(-4.0 * 60 ** 0.5)
    assert worst_gap([], 'sqrt_frames') == -np.inf
    with pytest.raises(ParameterError, match='gap rule must be one of'):
        worst_gap(short_bad, 'frames')
    accepted = accepted_by_rule(('sqrt_frames', 'per_frame'),
                                {'short': short_bad, 'long': long_bad}, rng)
    assert accepted == {('sqrt_frames', 'short'): True, ('sqrt_frames', 'long'): False,
                        ('per_frame', 'short'): False, ('per_frame', 'long'): True}


def test_relative_rule_measures_a_word_against_the_rest_of_its_utterance(rng):
    """
    The default rule spares a voice that fits poorly throughout and rejects one odd word.

    ``poor``: every word about -5 nat/frame below the phone loop (a voice the acoustic model
    fits badly); by gap x sqrt(frames) its worst word scores -5.5 * sqrt(40) = -34.8 (below
    -29.23, rejected), against the median of the others (-4.5) only -1.0 * sqrt(40) = -6.3
    (above -16.36, accepted). ``odd``: three words fit, one is 3.5 below the others' median
    -0.5: -3.5 * sqrt(30) = -19.2 (rejected), while by gap x sqrt(frames) -4 * sqrt(30) = -21.9
    passes.
    """
    poor = [(-5.0, 30), (-5.5, 40), (-4.5, 30), (-0.2, 20)]
    odd = [(-0.5, 30), (-0.8, 40), (-4.0, 30), (-0.2, 20)]
    assert worst_gap(poor, 'relative') == pytest.approx(-1.0 * 40 ** 0.5)
    assert worst_gap(odd, 'relative') == pytest.approx(-3.5 * 30 ** 0.5)
    assert worst_gap([(-2.0, 25)], 'relative') == pytest.approx(-10.0)  # alone: against 0
    assert worst_gap([], 'relative') == -np.inf
    assert worst_gap([(-np.inf, 20), (-1.0, 9)], 'relative') == -np.inf
    accepted = accepted_by_rule(('relative', 'sqrt_frames'), {'poor': poor, 'odd': odd}, rng)
    assert accepted == {('relative', 'poor'): True, ('relative', 'odd'): False,
                        ('sqrt_frames', 'poor'): False, ('sqrt_frames', 'odd'): True}


def test_phone_loop_witness_breaks_an_nbest_tie():
    """With phones, the sentence both witnesses are close to wins; distance stays the N-best's."""
    matcher = DocksMatcher(['turn left', 'turn right'])
    nbest = ['turn light']  # one phone from 'turn right' (R/L), two from 'turn left'
    assert matcher.match(nbest).sentence == 'turn right'
    left_phones = ['T', 'ER', 'N', 'L', 'EH', 'F', 'T']  # the phone loop heard "left"
    witnessed = matcher.match(nbest, left_phones + ['SIL'])
    assert witnessed.sentence == 'turn left'
    assert witnessed.distance == matcher.distance_to(nbest, 'turn left')[0]
    assert matcher.match(nbest, []).sentence == 'turn right'  # no phones: the paper's rule
    assert matcher.match([], left_phones).sentence is None  # phones alone are not enough


def test_segment_gaps_find_the_badly_fitting_word():
    """Each segment's gap is its per-frame score minus the phone loop's over its frames."""
    from binaural_ssl.speech.verify import MIN_WORD_FRAMES, segment_gaps

    phones = [('SIL', 0, 9, -10.0), ('K', 10, 19, -20.0), ('AH', 20, 39, -40.0)]
    words = [('<sil>', 0, 9, -10.0), ('cup', 10, 29, -30.0), ('box', 30, 39, -60.0)]
    # cup: -30 against the loop's -20 - 20 over 20 frames; box: -60 against -20 over 10 frames.
    gaps = segment_gaps(words, phones, 40)
    assert [g for g, _ in gaps] == pytest.approx([0.0, 0.5, -4.0])
    assert [n for _, n in gaps] == [10, 20, 10]
    short = [('a', 30, 30 + MIN_WORD_FRAMES - 2, -500.0)] + words[:2]
    assert len(segment_gaps(short, phones, 40)) == 2  # too short to count
    assert segment_gaps(words, [], 40) == ()


def test_matcher_distance_to_and_index():
    """distance_to measures the closest hypothesis; unknown sentences raise DataFormatError."""
    matcher = DocksMatcher(DOMAIN)
    assert matcher.distance_to(['turn left', 'turn right'], 'Turn right.') == (0, 0.0)
    assert matcher.distance_to([], 'turn left') == (None, 1.0)
    with pytest.raises(DataFormatError, match='not a domain sentence'):
        matcher.index('fly away')
    # The phone witness counts when it is closer: "turn light" is 1 phoneme from "turn right",
    # 2 from "turn left"; the phones are "turn left" exactly.
    left_phones = ['T', 'ER', 'N', 'L', 'EH', 'F', 'T']
    assert matcher.distance_to(['turn light'], 'turn left')[0] == 2
    assert matcher.distance_to(['turn light'], 'turn left', left_phones) == (0, 0.0)
    assert matcher.distance_to(['turn light'], 'turn right', left_phones)[0] == 1
    assert matcher.distance_to([], 'turn left', left_phones) == (None, 1.0)


def test_grammar_mode_accepts_on_the_phone_witness():
    """
    A garbled N-best with phones that read the grammar's sentence passes the distance test.

    The N-best "soon enough" (espeak's "turn left") is far from "turn left" in phonemes; the
    phone loop heard it: accepted, and rejected by distance without the phones.
    """
    speech = SpeechPipeline(DOMAIN, engine=FixedEngine(['soon enough']))
    far = speech.decide(['soon enough'], grammar_sentence='turn left', gap=0.0, margin=0.0)
    assert not far.accepted and 'phoneme distance' in far.reason
    heard = speech.decide(['soon enough'], grammar_sentence='turn left', gap=0.0, margin=0.0,
                          phones=['T', 'ER', 'N', 'L', 'EH', 'F', 'T'])
    assert heard.accepted and heard.candidate == 'turn left' and heard.distance == 0


def test_calibrate_takes_the_lowest_far_then_the_lowest_frr():
    """Among settings with FAR 0, the one rejecting no right choice wins (not the first)."""
    evidence = [Evidence(*e) for e in [
        (True, True, 0.1, 5.0), (True, True, 0.2, 5.0), (True, True, 0.4, 5.0),
        (True, False, 0.9, -3.0),   # a wrong choice: rejecting it costs nothing
        (False, False, 0.3, 1.0)]]
    # Distance 0.2 alone reaches FAR 0 too, but rejects a right choice (FRR(ok) 33 %).
    assert calibrate(evidence, max_frr=40.0) == (0.4, 5.0)
    # Without the gap test only the distance can reject: 0.2 (one right choice of three lost).
    assert calibrate(evidence, use_gap=False, max_frr=40.0) == (0.2, None)
    # FRR(ok) 0 required: the out-of-domain one can only go by its gap.
    assert calibrate(evidence, max_frr=0.0) == (0.4, 5.0)
    assert calibrate(evidence, use_gap=False, max_frr=0.0) == (0.4, None)
    # Nothing meets the limit: the loosest setting of the grid.
    assert calibrate(evidence, max_frr=-1.0) == (1.0, -3.0)


def test_calibrate_never_accepts_a_failed_verification_with_the_gap_test():
    """Evidence with gap -1e6 (partial grammar path) is rejected by any gap above it."""
    evidence = [Evidence(True, True, 0.2, 2.0), Evidence(True, True, 0.3, 1.5),
                Evidence(False, False, 0.1, -1e6)]
    max_d, min_g = calibrate(evidence, max_frr=0.0)
    assert min_g > -1e6 and max_d >= 0.3


class ScoringEngine(FixedEngine):
    """A fixed N-best whose ``best_path`` records what it was asked and returns a fixed score."""

    def __init__(self, texts, score):
        super().__init__(texts)
        self.score, self.asked = score, []

    def best_path(self, audio, sentences):
        """Return the first sentence with the fixed score over 100 frames."""
        self.asked.append(list(sentences))
        return PathScore(sentences[0], self.score, 100) if sentences else None


class FixedWhisper(FixedEngine):
    """A fixed N-best under Whisper's name, with fixed ``reading_score``s (None: unknown)."""

    name = 'whisper'
    calibration = 'whisper'
    scores_paths = False
    scores_readings = True

    def __init__(self, texts, scores=None):
        super().__init__(texts)
        self.scores, self.asked = dict(scores or {}), []

    def reading_score(self, audio, text):
        """Return the fixed score of ``text``; record that it was asked."""
        self.asked.append(text)
        return self.scores.get(text)


class PlainEngine(FixedEngine):
    """A fixed N-best from an engine that scores no word sequence at all."""

    name = 'plain'
    scores_paths = False


def test_whisper_defaults_are_its_own_calibration():
    """Whisper: pure DOCKS tests distance and its N-best margin; the grammar mode distance only."""
    def config(**settings):
        return SpeechPipeline(DOMAIN, SpeechConfig(**settings), engine=FixedWhisper([])).config

    assert not config().grammar_hypothesis  # Whisper's calibrated mode: pure DOCKS
    assert config().thresholds == Thresholds(0.3636, None, -1.886)
    assert config(grammar_hypothesis=True).thresholds == Thresholds(0.2308)
    assert config(min_gap=-10.0).min_gap == -10.0
    with pytest.raises(ParameterError, match='min_margin needs an engine that scores word'):
        SpeechPipeline(DOMAIN, SpeechConfig(min_margin=-10.0), engine=PlainEngine([]))


def _tone():
    audio = np.zeros((16000, 2), np.float32)
    audio[:, 0] = audio[:, 1] = 0.1 * np.sin(np.arange(16000) * 0.3)
    return audio


def test_whisper_margin_weighs_the_chosen_sentence_against_the_first_reading_outside():
    """Margin = score(chosen) - score(first N-best reading outside the domain), nat per token."""
    engine = FixedWhisper(['turn left', 'turn loft', 'burn left'],
                          {'turn left': -0.5, 'turn loft': -0.3, 'burn left': -0.1})
    speech = SpeechPipeline(DOMAIN, SpeechConfig(grammar_hypothesis=False,
                                                 phone_hypothesis=False, min_gap=None,
                                                 reject_threshold=0.5, min_margin=-1.0,
                                                 rescore_min_margin=None),
                            engine=engine)
    result = speech.recognize(_tone())
    # 'turn left' is a domain sentence: it never competes; 'burn left' is not asked.
    assert sorted(engine.asked) == ['turn left', 'turn loft']
    assert result.accepted and result.sentence == 'turn left'
    assert result.nbest_margin == pytest.approx(-0.2) and result.nbest_alternative == 'turn loft'
    engine.scores['turn left'] = -3.0
    result = speech.recognize(_tone())
    assert not result.accepted and 'N-best margin -2.70 < -1.00' in result.reason
    # A sentence rejected by its distance is not scored; nothing outside: nothing competes.
    engine.texts, engine.asked = ['the cat sat on the mat'], []
    assert not speech.recognize(_tone()).accepted and engine.asked == []
    engine.texts = ['turn left']
    result = speech.recognize(_tone())
    assert result.accepted and result.nbest_margin == np.inf and engine.asked == []
    # A sentence the engine cannot score loses to a reading it can.
    engine.texts, engine.scores = ['turn loft'], {'turn loft': -0.3}
    assert speech.reading_margin(np.zeros(1600, np.float32), 'turn left',
                                 engine.texts) == ('turn loft', -np.inf)


def test_nbest_margin_formula():
    """(grammar path score - alternative's) / sqrt(frames); +inf with nothing to compete."""
    grammar = PathScore('turn left', -100.0, 100)
    assert nbest_margin(grammar, PathScore('turn loft', -50.0, 100)) == pytest.approx(-5.0)
    assert nbest_margin(grammar, None) == np.inf
    assert nbest_margin(None, PathScore('turn loft', -50.0, 100)) == -np.inf


def test_margin_defaults_validation_and_decision():
    """The grammar mode tests the calibrated margin; pure DOCKS has none; bad values refused."""
    engine = FixedEngine([])

    def min_margin(**settings):
        return SpeechPipeline(DOMAIN, SpeechConfig(**settings), engine=engine).config.min_margin

    assert min_margin() == -17.16
    assert min_margin(grammar_hypothesis=False) is None
    assert min_margin(gap_rule='per_frame') is None
    for bad in ('auto', float('nan'), float('inf')):
        with pytest.raises(ParameterError, match='min_margin'):
            SpeechConfig(min_margin=bad)
    speech = SpeechPipeline(DOMAIN, SpeechConfig(min_margin=-10.0), engine=engine)
    common = {'grammar_sentence': 'turn left', 'gap': 0.0}
    tested = Thresholds(1.0, -50.0, -10.0)
    lost = speech.decide(['turn loft'], margin=-12.0, thresholds=tested, **common)
    assert not lost.accepted and 'N-best margin -12.00 < -10.00' in lost.reason
    assert speech.decide(['turn loft'], margin=-8.0, thresholds=tested, **common).accepted
    assert speech.decide(['turn loft'], margin=None, thresholds=tested, **common).accepted
    assert speech.decide(['turn loft'], margin=-12.0, thresholds=Thresholds(1.0, -50.0),
                         **common).accepted
    assert not speech.decide(['turn loft'], margin=-12.0, **common).accepted  # its own


def test_recognize_weighs_only_readings_outside_the_domain():
    """The N-best's domain sentences never compete; the margin decides the rejection."""
    engine = ScoringEngine(['turn left', 'turn loft', 'burn left'], score=-10.0)
    speech = SpeechPipeline(DOMAIN, SpeechConfig(min_gap=-50.0, min_margin=-0.5),
                            engine=engine)
    speech.verifier = FixedVerifier('turn left', [(-0.1, 40)])
    audio = _tone()
    result = speech.recognize(audio)
    assert engine.asked == [['turn loft', 'burn left']]
    # The fixed verifier's grammar path scores -4 over 40 frames; the alternative -10.
    assert result.nbest_margin == pytest.approx((-4.0 + 10.0) / np.sqrt(40))
    assert result.accepted and result.nbest_alternative == 'turn loft'
    engine.score = 0.0
    result = speech.recognize(audio)
    assert not result.accepted and 'N-best margin' in result.reason
    assert result.to_dict()['nbest_margin'] == pytest.approx(-4.0 / np.sqrt(40), abs=1e-3)
    # Without a margin test the alternatives are not decoded at all.
    untested = SpeechPipeline(DOMAIN, SpeechConfig(min_gap=-50.0, min_margin=None),
                              engine=engine)
    untested.verifier = FixedVerifier('turn left', [(-0.1, 40)])
    engine.asked.clear()
    result = untested.recognize(audio)
    assert engine.asked == [] and result.nbest_margin is None and result.accepted


def test_calibrate_with_margin_finds_the_margin_only_it_separates():
    """An out-of-domain rendering with a domain-like distance and gap goes by its margin."""
    evidence = [Evidence(*e) for e in [(True, True, 0.1, 5.0), (True, True, 0.2, 4.0),
                                       (True, True, 0.3, 3.0), (False, False, 0.2, 4.5)]]
    margins = np.array([1.0, 0.5, 2.0, -3.0])
    max_d, min_g, min_m = calibrate_with_margin(evidence, margins, max_frr=0.0)
    assert -3.0 < min_m <= 0.5
    rows = margin_gated(evidence, margins, min_m)
    assert [e.gap > -1e6 for e in rows] == [True, True, True, False]
    assert max_d >= 0.3 and min_g <= 3.0
    # Margins that cannot help leave the two-threshold calibration (no margin test).
    assert calibrate_with_margin(evidence[:3], margins[:3], max_frr=0.0)[2] is None


def test_infinite_margins_are_flagged_in_json():
    """+-inf margins become +-1e6 in the result's JSON (no infinity in JSON), others rounded."""
    from binaural_ssl.speech.pipeline import finite_or_flag, RecognitionResult

    assert finite_or_flag(np.inf) == 1e6 and finite_or_flag(-np.inf) == -1e6
    assert finite_or_flag(-3.5) == -3.5
    for margin, shown in ((np.inf, 1e6), (-np.inf, -1e6), (-2.34567, -2.346), (None, None)):
        result = RecognitionResult(start_s=0.0, end_s=1.0, sentence=None, channel='left',
                                   nbest_margin=margin)
        assert json.loads(json.dumps(result.to_dict()))['nbest_margin'] == shown


def test_pure_docks_without_a_gap_test_never_builds_the_grammar():
    """Whisper-like pure DOCKS with phones only: the phone loop runs, the grammar does not."""
    engine = FixedWhisper(['turn left'], {'turn left': -0.1})
    speech = SpeechPipeline(DOMAIN, SpeechConfig(grammar_hypothesis=False), engine=engine)
    assert not speech.plan.grammar
    result = speech.recognize(_tone())
    assert speech.verifier._grammar is None and result.grammar_sentence is None
    assert result.verification_gap is None and result.sentence == 'turn left'
    recorded = SpeechPipeline(DOMAIN, SpeechConfig(grammar_hypothesis=False,
                                                   decode_grammar=True), engine=engine)
    recorded.recognize(_tone())
    assert recorded.verifier._grammar is not None            # the benchmark's records


def test_rescoring_lets_the_recognizer_weigh_the_closest_sentences():
    """A drifted N-best: the shortlist's best forced score wins when it beats the free reading."""
    engine = FixedWhisper(['turn loft please'], {'turn loft please': -1.0, 'turn left': -0.6,
                                                 'turn right': -1.5})
    speech = SpeechPipeline(DOMAIN, SpeechConfig(phone_hypothesis=False, reject_threshold=0.2,
                                                 rescore_size=2, rescore_min_margin=0.1),
                            engine=engine)
    result = speech.recognize(_tone())
    assert result.accepted and result.sentence == 'turn left'
    assert result.rescored.margin == pytest.approx(0.4) and result.rescored.size == 2
    assert result.to_dict()['rescored'] == {
        'sentence': 'turn left', 'size': 2, 'margin': 0.4, 'runner_up': 0.9,
        'docks_accepted': False}
    # Only the two closest sentences were forced (and the free reading, once).
    assert sorted(engine.asked) == ['turn left', 'turn loft please', 'turn right']
    # Below the margin: DOCKS's rejection stands and says why the rescoring did not help.
    engine.scores['turn left'] = -1.2
    result = speech.recognize(_tone())
    assert not result.accepted and 'rescored' in result.reason and '-0.20 < 0.10' in result.reason
    # An exact DOCKS match is not rescored; rescore_min_margin=None switches it off.
    engine.texts, engine.asked = ['turn left'], []
    assert speech.recognize(_tone()).rescored is None
    off = SpeechPipeline(DOMAIN, SpeechConfig(phone_hypothesis=False, reject_threshold=0.2,
                                              rescore_min_margin=None), engine=engine)
    engine.texts = ['turn loft please']
    assert off.recognize(_tone()).rescored is None
    with pytest.raises(ParameterError, match='rescore_size must be between 1 and 500'):
        SpeechConfig(rescore_size=0)


def test_a_domain_too_large_for_the_grammar_search_is_refused_at_once():
    """A decision that searches the domain grammar refuses a domain beyond its bound."""
    from binaural_ssl.speech.engines.pocketsphinx import MAX_GRAMMAR_SENTENCES

    large = [f'turn left number {k}' for k in range(MAX_GRAMMAR_SENTENCES + 1)]
    with pytest.raises(ParameterError, match=f'at most {MAX_GRAMMAR_SENTENCES} sentences'):
        SpeechPipeline(large, engine=FixedEngine([]))


def test_the_span_margin_weighs_only_the_words_that_differ():
    """Substitution, insertion, deletion: the differing words and the word after each."""
    from binaural_ssl.speech.rescore import span_margin

    own = [('bring', -0.1), ('me', -0.1), ('the', -0.1), ('blue', -0.2), ('book', -6.0)]
    read = [('bring', -0.1), ('me', -0.1), ('the', -0.1), ('blue', -0.2), ('plate', -0.5)]
    span = span_margin(own, read)
    assert span.words == ('book',) and span.read == ('plate',)
    assert span.margin == pytest.approx(-5.5)
    # An insertion in the reading ("big"): the next common word is the context both sides.
    inserted = read[:3] + [('big', -0.3), ('blue', -0.4), ('book', -0.2)]
    span = span_margin(own, inserted)
    assert span.words == () and span.read == ('big',)
    assert span.margin == pytest.approx(-0.2 - (-0.3 - 0.4))
    # A deletion (the reading lacks "blue").
    span = span_margin(own, read[:3] + [('book', -0.1)])
    assert span.words == ('blue',) and span.margin == pytest.approx(-6.2 + 0.1)
    assert span_margin(own, own).margin == 0.0 and span_margin(None, own).margin == -np.inf


class WordWhisper(FixedWhisper):
    """FixedWhisper with fixed per-word scores (``reading_word_scores``)."""

    def __init__(self, texts, scores, words):
        super().__init__(texts, scores)
        self.words = words

    def reading_word_scores(self, audio, text):
        """Return the fixed per-word scores of ``text``."""
        return self.words.get(text)


def test_a_sentence_not_read_is_acted_on_only_on_evidence_for_its_words():
    """The rescored sentence: accepted above the span margin, confirm below (never published)."""
    engine = WordWhisper(['turn loft please'], {'turn loft please': -1.0, 'turn left': -0.6,
                                                'turn right': -1.5},
                         {'turn left': [('turn', -0.1), ('left', -2.0)],
                          'turn loft please': [('turn', -0.1), ('loft', -1.0),
                                               ('please', -0.5)]})
    config = SpeechConfig(phone_hypothesis=False, reject_threshold=0.2, rescore_size=2,
                          rescore_min_margin=0.1, span_min_margin=-3.0)
    result = SpeechPipeline(DOMAIN, config, engine=engine).recognize(_tone())
    assert result.status == 'accepted' and result.sentence == 'turn left'
    assert result.span.words == ('left',) and result.span.margin == pytest.approx(-0.5)
    assert result.to_dict()['span'] == {'words': 'left', 'read': 'loft please', 'margin': -0.5}
    strict = SpeechPipeline(DOMAIN, replace(config, span_min_margin=0.0), engine=engine)
    result = strict.recognize(_tone())
    assert result.status == 'confirm' and result.sentence is None and not result.accepted
    assert result.candidate == 'turn left' and result.reason.startswith('confirm: ')
    assert result.to_dict()['status'] == 'confirm'
    # An exact match is what the recognizer read: no span is weighed.
    engine.texts = ['turn left']
    result = strict.recognize(_tone())
    assert result.status == 'accepted' and result.span is None
    # None switches the test off; the calibrated default is the engine's record.
    assert not SpeechPipeline(DOMAIN, replace(config, span_min_margin=None),
                              engine=engine).plan.span
