"""
What the demo saw, and the per-utterance summary and plot made from it (pure, no rclpy).

A :class:`Timeline` holds time-stamped samples (seconds since the demo started) of the
ground truth (``/scene/utterance``, ``/scene/source_azimuth``), the neck yaw
(``/joint_states``), the SSL estimates (``/ssl/azimuth``, head-relative, stamped at the end of
their window), the controller's status and the ASR results. :func:`summarize` cuts it into
utterances and reports, for each, the true and recognized sentence, the true and estimated
world azimuth and the SSL iterations until the head locked.

Iterations until locked. If the head controller's status (``/head_controller/status``)
reports a new lock (its ``locks`` count grew) during the utterance, its
``iterations_to_lock`` is used (the controller counts only
the estimates it acted on, as the paper's localize -> turn -> localize protocol). Otherwise the
demo counts the SSL estimates published from the utterance start until the head first settles
(yaw still for ``settle_s``) with the talker within ``lock_tolerance_deg`` of the nose (track)
or of the listening offset on either ear (listen).
"""

from dataclasses import dataclass, field

from binaural_ssl.angles import wrap_deg
import numpy as np


@dataclass
class Timeline:
    """Samples of every topic the demo watches; times in s since the demo started."""

    utterances: list[tuple[float, str]] = field(default_factory=list)
    talker: list[tuple[float, float]] = field(default_factory=list)        # world deg
    yaw: list[tuple[float, float]] = field(default_factory=list)           # deg
    ssl: list[tuple[float, float, float]] = field(default_factory=list)    # stamp, head deg, var
    status: list[tuple[float, dict]] = field(default_factory=list)
    asr: list[tuple[float, dict]] = field(default_factory=list)            # receipt, result

    def yaw_at(self, t_s: float) -> float | None:
        """Return the neck yaw (deg) at ``t_s``, linearly interpolated; None before any."""
        if not self.yaw:
            return None
        cached = self.__dict__.get('_yaw_arrays')       # not a field: asdict() leaves it out
        if cached is None or cached[0].size != len(self.yaw):
            cached = (np.array([t for t, _ in self.yaw]), np.array([v for _, v in self.yaw]))
            self.__dict__['_yaw_arrays'] = cached
        return float(np.interp(t_s, *cached))

    def talker_at(self, t_s: float) -> float | None:
        """Return the talker's world azimuth (deg) last announced at or before ``t_s``."""
        value = None
        for t, azimuth in self.talker:
            if t > t_s:
                break
            value = azimuth
        return value


@dataclass
class UtteranceSummary:
    """One utterance of the demo."""

    start_s: float
    end_s: float
    true_sentence: str
    recognized: str | None
    status: str
    true_azimuth_deg: float | None
    estimated_azimuth_deg: float | None
    iterations_to_lock: int | None
    lock_time_s: float | None
    start_offset_deg: float | None = None
    errors_deg: list = field(default_factory=list)
    answer_s: float | None = None      # when the result was received

    @property
    def correct(self) -> bool:
        """Return True when the recognized sentence is the true one."""
        return self.recognized is not None and self.recognized == self.true_sentence


def circular_median_deg(values_deg) -> float:
    """Return the value minimizing the summed angular distance (robust circular centre)."""
    values = np.asarray(values_deg, dtype=np.float64)
    distances = np.abs(wrap_deg(values[:, None] - values[None, :])).sum(axis=1)
    return float(values[int(np.argmin(distances))])


def _pick_result(results: list[tuple[float, dict]]) -> tuple[float | None, dict | None]:
    """Return the (receipt time, result) answering an utterance: the longest accepted one."""
    if not results:
        return None, None
    accepted = [(t, r) for t, r in results if r.get('sentence')]
    pool = accepted or results
    return max(pool, key=lambda tr: float(tr[1].get('end_s', 0)) - float(tr[1].get('start_s', 0)))


def _settled_lock(timeline: Timeline, start_s: float, end_s: float, talker_deg: float, *,
                  mode: str, listening_offset_deg: float, tolerance_deg: float,
                  settle_s: float) -> float | None:
    """Return the first time the head is still with the talker at a target azimuth."""
    samples = [(t, y) for t, y in timeline.yaw if start_s <= t <= end_s]
    targets = [0.0] if mode == 'track' else [0.0, listening_offset_deg, -listening_offset_deg]
    for i, (t, yaw) in enumerate(samples):
        if samples[-1][0] < t + settle_s:
            return None
        relative = float(wrap_deg(talker_deg - yaw))
        if min(abs(float(wrap_deg(relative - target))) for target in targets) > tolerance_deg:
            continue
        later = [y for tt, y in samples[i:] if tt <= t + settle_s]
        if max(later) - min(later) < 1.0:
            return t
    return None


def summarize(timeline: Timeline, *, end_s: float, mode: str = 'listen',
              listening_offset_deg: float = 50.0, lock_tolerance_deg: float = 10.0,
              settle_s: float = 0.4) -> list[UtteranceSummary]:
    """Cut the timeline into utterances and summarize each (see the module docstring)."""
    summaries = []
    starts = timeline.utterances
    bounds = [(start_s, starts[i + 1][0] if i + 1 < len(starts) else end_s)
              for i, (start_s, _) in enumerate(starts)]
    owner = {}          # ASR result index -> utterance index (largest time overlap)
    for k, (_, r) in enumerate(timeline.asr):
        try:
            r_start, r_end = float(r['start_s']), float(r['end_s'])
        except (KeyError, TypeError, ValueError):
            continue
        overlaps = [min(r_end, b) - max(r_start, a) for a, b in bounds]
        if overlaps and max(overlaps) > 0:
            owner[k] = int(np.argmax(overlaps))
    for i, (start_s, text) in enumerate(starts):
        stop_s = bounds[i][1]
        results = [(t, r) for k, (t, r) in enumerate(timeline.asr) if owner.get(k) == i]
        answer_s, result = _pick_result(results)
        # The room announces the azimuth with the sentence (just before it, same instant).
        talker_deg = timeline.talker_at(min(start_s + 0.2, stop_s - 1e-3))
        estimates = []
        for stamp, head_deg, _ in timeline.ssl:
            yaw = timeline.yaw_at(stamp) if start_s <= stamp < stop_s else None
            if yaw is not None:
                estimates.append((stamp, float(wrap_deg(head_deg + yaw))))
        estimated = circular_median_deg([w for _, w in estimates]) if estimates else None

        iterations, lock_s = None, None
        locks_before = max([int(st.get('locks', 0)) for t, st in timeline.status
                            if t < start_s] or [0])
        for t, status in timeline.status:
            if start_s <= t < stop_s and status.get('locked') and \
                    int(status.get('locks', 0)) > locks_before and \
                    status.get('iterations_to_lock') is not None:
                iterations, lock_s = int(status['iterations_to_lock']), t
                break
        if iterations is None and talker_deg is not None:
            lock_s = _settled_lock(timeline, start_s, stop_s, talker_deg, mode=mode,
                                   listening_offset_deg=listening_offset_deg,
                                   tolerance_deg=lock_tolerance_deg, settle_s=settle_s)
            if lock_s is not None:
                iterations = sum(1 for stamp, _ in estimates if stamp <= lock_s)
        yaw_start = timeline.yaw_at(start_s)
        offset = None if talker_deg is None or yaw_start is None else \
            float(wrap_deg(talker_deg - yaw_start))
        # Fig. 10a analog: how far the nose is from the talker at each SSL window.
        errors = [] if talker_deg is None else [
            round(abs(float(wrap_deg(talker_deg - timeline.yaw_at(stamp)))), 2)
            for stamp, _ in estimates]
        status = 'accepted' if result and result.get('sentence') else (
            result.get('status', 'rejected') if result else 'none')
        summaries.append(UtteranceSummary(
            start_s=start_s, end_s=stop_s, true_sentence=text,
            recognized=result.get('sentence') if result else None, status=status,
            true_azimuth_deg=talker_deg, estimated_azimuth_deg=estimated,
            iterations_to_lock=iterations, lock_time_s=lock_s, start_offset_deg=offset,
            errors_deg=errors, answer_s=answer_s))
    return summaries


def _deg(value: float | None) -> str:
    return '   -  ' if value is None else f'{value:+6.1f}'


def format_summary(summaries: list[UtteranceSummary]) -> str:
    """Return the summary table (one block per utterance) and the totals."""
    lines = []
    for i, s in enumerate(summaries, 1):
        mark = 'OK ' if s.correct else ('-- ' if s.recognized is None else 'ERR')
        lines.append(
            f'{i:2d}. t={s.start_s:5.1f}s  talker {_deg(s.true_azimuth_deg)} deg  '
            f'SSL {_deg(s.estimated_azimuth_deg)} deg  iterations to lock '
            f'{s.iterations_to_lock if s.iterations_to_lock is not None else "-"}')
        lines.append(f'    said:  "{s.true_sentence}"')
        lines.append(f'    heard: {mark} ' + (f'"{s.recognized}"' if s.recognized is not None
                                              else f'(nothing: {s.status})'))
    n = len(summaries)
    correct = sum(s.correct for s in summaries)
    errors = [abs(wrap_deg(s.estimated_azimuth_deg - s.true_azimuth_deg)) for s in summaries
              if s.estimated_azimuth_deg is not None and s.true_azimuth_deg is not None]
    iterations = [s.iterations_to_lock for s in summaries if s.iterations_to_lock is not None]
    lines.append(
        f'{correct}/{n} sentences recognized correctly; SSL median error '
        + (f'{float(np.median(errors)):.1f} deg' if errors else 'n/a')
        + '; locked in ' + (f'{len(iterations)}/{n} utterances, median '
                            f'{float(np.median(iterations)):.0f} iterations'
                            if iterations else '0 utterances'))
    return '\n'.join(lines)


def plot_timeline(timeline: Timeline, summaries: list[UtteranceSummary], path) -> None:
    """Write a PNG: talker azimuth, head yaw and SSL estimates (world, deg) over time."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(11, 5.5), dpi=110)
    if timeline.talker:
        end_s = max([t for t, _ in timeline.yaw] + [t for t, _ in timeline.talker])
        t = [s for s, _ in timeline.talker] + [end_s]
        values = [a for _, a in timeline.talker] + [timeline.talker[-1][1]]
        ax.step(t, values, where='post', color='tab:red', lw=2, label='talker (world)')
    if timeline.yaw:
        ax.plot([s for s, _ in timeline.yaw], [y for _, y in timeline.yaw], color='tab:blue',
                lw=1.5, label='head yaw')
    world = [(stamp, wrap_deg(head + timeline.yaw_at(stamp))) for stamp, head, _ in timeline.ssl
             if timeline.yaw_at(stamp) is not None]
    if world:
        ax.plot([s for s, _ in world], [w for _, w in world], '.', color='tab:green', ms=4,
                label='SSL estimate (world)')
    for s in summaries:
        ax.axvline(s.start_s, color='0.8', lw=0.8, zorder=0)
        label = (s.recognized or f'({s.status})')
        label = label if len(label) < 30 else label[:28] + '..'
        ax.text(s.start_s + 0.1, 97, label, fontsize=6, rotation=90, va='bottom',
                color='tab:green' if s.correct else ('tab:red' if s.recognized else 'tab:gray'))
        if s.lock_time_s is not None:
            ax.plot([s.lock_time_s], [timeline.yaw_at(s.lock_time_s)], 'kv', ms=5)
    ax.set_ylim(-100, 190)
    ax.set_yticks(range(-90, 91, 30))
    ax.set_xlabel('time (s)')
    ax.set_ylabel('azimuth (deg, +left)')
    ax.set_title('binaural-ssl demo: talker, head yaw and SSL (v = locked); top: what was '
                 'heard (green right, red wrong)', fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(loc='lower right', fontsize=8)
    fig.tight_layout()
    fig.savefig(str(path))
    plt.close(fig)


def status_line(timeline: Timeline, now_s: float, *, total_utterances: int) -> str:
    """Return the live one-line status."""
    talker = timeline.talker_at(now_s)
    yaw = timeline.yaw[-1][1] if timeline.yaw else None
    ssl = timeline.ssl[-1][1] if timeline.ssl else None
    state = timeline.status[-1][1].get('state', '?') if timeline.status else '-'
    heard = '-'
    if timeline.asr:
        result = timeline.asr[-1][1]
        heard = f'"{result["sentence"]}"' if result.get('sentence') else \
            f'({result.get("status", "rejected")})'
    text = (f't={now_s:5.1f}s utt {len(timeline.utterances)}/{total_utterances} | talker '
            f'{_deg(talker)} | head {_deg(yaw)} | ssl {_deg(ssl)} ({len(timeline.ssl)}) | '
            f'{state} | heard {heard}')
    return text if len(text) <= 150 else text[:147] + '...'
