"""
How the simulated training set is built: ``TrainingRecipe`` and the simulator's constants.

``binaural_ssl.lab.training.simulated_dataset`` renders the data set a recipe describes;
``binaural-ssl train`` builds the recipe from its options (``LAB_VARIETY``, ``ONE_BOX``) and
stores it in the model's metadata. Apart from the simulator: ``train --manifest`` reads the
recipe's windows and model settings without importing it. The runtime's side, fitting a model
on any data set, is ``binaural_ssl.localization.training``.
"""

from dataclasses import asdict, dataclass, field

from binaural_ssl.audio import SAMPLE_RATE
from binaural_ssl.errors import ParameterError
from binaural_ssl.localization.training import ANGLE_STEP
from binaural_ssl.ranges import check_ranges, Range
import numpy as np
import numpy.typing as npt


def default_conditions() -> tuple[dict, ...]:
    """Return the training conditions of the default recipe (room, ego noise, levels)."""
    return (
        {'name': 'anechoic', 'rt60_s': None, 'ego_noise_db_spl': None, 'speech_db_spl': 60.0},
        {'name': 'room025', 'rt60_s': 0.25, 'ego_noise_db_spl': None, 'speech_db_spl': 60.0},
        {'name': 'room04', 'rt60_s': 0.4, 'ego_noise_db_spl': None, 'speech_db_spl': 60.0},
        {'name': 'fan_room04', 'rt60_s': 0.4, 'ego_noise_db_spl': 60.0, 'speech_db_spl': 80.0},
        {'name': 'fan_room05', 'rt60_s': 0.5, 'ego_noise_db_spl': 60.0, 'speech_db_spl': 72.0},
        {'name': 'fan_room03_snr6', 'rt60_s': 0.3, 'ego_noise_db_spl': 60.0,
         'speech_db_spl': 66.0},
    )


# TrainingRecipe's bounds (``binaural_ssl.ranges``); the angle step must also divide 180 deg
# and a regression span be 0 (none) or at least 10 deg.
RECIPE_RANGES = {
    'sample_rate_hz': SAMPLE_RATE,
    'angle_step_deg': ANGLE_STEP,
    'bursts_per_angle': Range(0, 1000, '', 'noise bursts rendered per angle'),
    'utterances_per_angle': Range(0, 1000, '', 'utterances rendered per angle'),
    'off_grid_per_condition': Range(0, 1000, '', 'off-grid renderings per condition'),
    'off_grid_frontal_per_condition': Range(0, 1000, '', 'frontal off-grid renderings'),
    'epochs': Range(1, 10000, '', 'MLP training epochs'),
    'mlp_weight_decay': Range(0.0, 0.1, '', 'MLP weight decay'),
    'regression_span_deg': Range(0.0, 90.0, 'deg', 'span of the regression heads'),
    'regression_heads': Range(1, 20, '', 'regression heads'),
    'regression_epochs': Range(1, 10000, '', 'regression training epochs'),
    'room_poses_per_angle': Range(1, 20, '', 'room head poses per angle'),
    'room_yaw_range_deg': Range(0.0, 180.0, 'deg', 'head yaw range of the room poses'),
    'room_default_pose_fraction': Range(0.0, 1.0, '', 'renders at the default pose'),
    'room_size_jitter': Range(0.0, 0.5, '', 'relative room size jitter'),
    'room_position_jitter_m': Range(0.0, 3.0, 'm', 'head position jitter'),
    'fan_level_jitter_db': Range(0.0, 12.0, 'dB', 'fan level jitter'),
    'wall_talker_fraction': Range(0.0, 1.0, '', 'posed renders with the talker near a wall'),
    'room_variety_passes': Range(0, 10, '', 'extra posed passes in drawn rooms'),
}
TRAINING_MAX_ASPECT = 1.6
"""A drawn training room is at most this many times longer than wide (the unseen-room
benchmark holds out the longer rooms)."""
VARIETY_BOUNDS = {'room_size_range_m': (3.0, 12.0), 'room_rt60_range_s': (0.2, 0.9),
                  'distance_range_m': (0.5, 3.0)}
"""Where the drawn ranges of a ``TrainingRecipe`` may lie."""
LAB_VARIETY = {'room_size_range_m': (3.5, 10.0), 'room_rt60_range_s': (0.2, 0.9),
               'distance_range_m': (0.5, 3.0), 'fan_level_jitter_db': 6.0,
               'room_position_jitter_m': 3.0, 'room_yaw_range_deg': 180.0,
               'wall_talker_fraction': 0.0, 'room_variety_passes': 0, 'mlp_weight_decay': 3e-3}
"""The recipe fields of ``binaural-ssl train --lab-variety``: the rooms a lab meets, spread over
the posed renders instead of added to them (measured, not shipped)."""
ONE_BOX = {'room_size_range_m': (), 'room_rt60_range_s': (), 'distance_range_m': (),
           'fan_level_jitter_db': 0.0, 'wall_talker_fraction': 0.0, 'room_variety_passes': 0,
           'mlp_weight_decay': 3e-3}
"""The recipe fields of ``binaural-ssl train --one-box``: the recipe before the variety pass
(one room box; ``kemar_16k_full`` and the earlier ``kemar_16k``)."""


@dataclass(frozen=True)
class TrainingRecipe:
    """
    How the default simulated training set is built (stored in the model metadata).

    Attributes
    ----------
    sample_rate_hz : int
        Rate of the model.
    head : str
        Simulator head name or path (``'kemar'``).
    full_circle : bool
        Train angles over 360 deg (else the paper's frontal -90..90 deg).
    angle_step_deg : float
        Spacing of the trained angles (15 deg in the paper).
    window_s, hop_s : float
        Analysis windows cut from each rendered clip.
    bursts_per_angle : int
        White-noise bursts per angle and condition (Fig. 6).
    burst_s : float
        Length of a burst.
    utterances_per_angle : int
        Speech utterances per angle and condition.
    off_grid_per_condition : int
        Extra sources at random off-grid azimuths per condition (soft targets).
    off_grid_frontal_per_condition : int
        Further off-grid sources per condition within the regression head's span of the
        nose (``regression_span_deg``, or 60 deg without a head): the head's continuous
        targets, and soft targets for the MLP where the paper reports its finest resolution.
    conditions : tuple of dict
        Each with ``name, rt60_s, ego_noise_db_spl, speech_db_spl``.
    room_poses_per_angle : int
        In a room, the sources of one trained angle are split into this many renders, each
        with its own head pose (1..20).
    room_yaw_range_deg : float
        In a room, each render turns the head (and the source with it, so the head-relative
        azimuth stays the target) to a random yaw uniform in +-this (0..180 deg; 0 = the
        head always faces the room's x axis): the model must not learn one orientation's
        reflection pattern.
    room_position_jitter_m : float
        In a room, each render moves the head centre by up to +-this along x and y from the
        room's default position (0..3 m), clipped so the source stays 0.2 m from the walls.
    room_default_pose_fraction : float
        Probability (0..1) that a posed room render keeps the default pose instead (yaw 0,
        the room's default head position).
    room_size_jitter : float
        In a room, each posed render also scales the room's length and width by a factor
        uniform in 1 +- this (0..0.5; 0 = the default box only; never narrower than twice the
        source distance plus 1 m), so that the model hears other rooms than one box.
    room_keep_default_pose : bool
        With random poses, render each room condition twice: once entirely at the default
        pose (the data of a recipe without poses), once with the random poses.
    room_size_range_m : tuple of float
        ``(lo, hi)``: each posed render (of the variety passes, if any) draws the room's
        length and width uniform in this range (3..12 m), rejecting boxes longer than
        ``TRAINING_MAX_ASPECT`` times their width, and the height in 2.6..3.4 m; () = the
        condition's box (``room_size_jitter``).
    room_rt60_range_s : tuple of float
        ``(lo, hi)``: each posed render draws its RT60 uniform in this range (0.2..0.9 s)
        instead of the condition's; () = the condition's.
    distance_range_m : tuple of float
        ``(lo, hi)``: each posed render draws the talker distance uniform in this range
        (0.5..3 m; capped so the talker fits in the drawn room); () = 1.6 m.
    fan_level_jitter_db : float
        Each render of a condition with ego noise moves the fan level by up to +-this
        (0..12 dB) while the speech level stays: the SNR varies with it.
    wall_talker_fraction : float
        Probability (0..1) that a posed render moves the head so that the talker stands
        0.3-1 m from the wall it faces (a strong early reflection close behind the direct
        sound, as at the side of a narrow room).
    room_variety_passes : int
        0..10: keep the renders of the recipe without ``room_size_range_m``,
        ``room_rt60_range_s``, ``distance_range_m``, ``fan_level_jitter_db`` and
        ``wall_talker_fraction``, and render every room condition this many times more, posed
        in drawn rooms with those settings (any head yaw, the head anywhere the talker fits,
        pass ``n`` from seed ``seed + 10 n``): more data, not the same data spread over more
        rooms. 0 = the settings apply to the posed renders themselves.
    epochs : int
        MLP training epochs.
    mlp_weight_decay : float
        Adam weight decay of the MLP (0..0.1). On one room box 3e-3 instead of 1e-4 lifted
        held-out iCub-like bin accuracy by about 2 points: the rendered windows of one source
        are correlated and a weakly regularized MLP learned them by heart. With the variety
        pass (more and more varied windows) 1e-3 fits better.
    regression_span_deg : float
        Train the sub-bin regression head on the windows with ``|azimuth|`` up to this
        (10..90 deg; 0 = no head). It spans more than the localizer's
        ``regression_within_deg`` (45 deg) so that the head is not biased at the edges.
    regression_epochs : int
        Training epochs of the regression head.
    regression_heads : int
        Regression heads trained from consecutive seeds and averaged (1..20; stored as one
        wider head). Five instead of one, with ``LocalizerConfig.regression_min_confidence``
        0.6, lowered the iCub-like off-grid error within 40 deg from 2.55 to 2.2 deg on the
        benchmark's full set and from 2.33 to 2.26 deg on a second rendering (seed 7):
        single heads from different seeds scatter by about 0.1 deg there.
    seed : int
        Seed of every random choice (rendering, initialization, batch order).

    """

    sample_rate_hz: int = 16000
    head: str = 'kemar'
    full_circle: bool = False
    angle_step_deg: float = 15.0
    window_s: float = 0.5
    hop_s: float = 0.25
    bursts_per_angle: int = 2
    burst_s: float = 1.0
    utterances_per_angle: int = 18
    off_grid_per_condition: int = 120
    off_grid_frontal_per_condition: int = 120
    conditions: tuple = field(default_factory=default_conditions)
    room_poses_per_angle: int = 4
    room_yaw_range_deg: float = 90.0
    room_position_jitter_m: float = 0.5
    room_default_pose_fraction: float = 0.0
    room_size_jitter: float = 0.0
    room_keep_default_pose: bool = True
    room_size_range_m: tuple = (3.5, 10.0)
    room_rt60_range_s: tuple = (0.2, 0.9)
    distance_range_m: tuple = (0.5, 3.0)
    fan_level_jitter_db: float = 6.0
    wall_talker_fraction: float = 0.5
    room_variety_passes: int = 1
    epochs: int = 80
    mlp_weight_decay: float = 1e-3
    regression_span_deg: float = 60.0
    regression_epochs: int = 40
    regression_heads: int = 5
    seed: int = 2018

    def __post_init__(self) -> None:
        """Validate the values."""
        check_ranges(self, RECIPE_RANGES)
        if 180.0 % self.angle_step_deg:
            raise ParameterError('angle_step_deg must divide 180 and be between 1 and 90 deg, '
                                 f'got {self.angle_step_deg}')
        if self.bursts_per_angle + self.utterances_per_angle == 0:
            raise ParameterError('need at least one burst or utterance per angle')
        if not (self.regression_span_deg == 0.0 or self.regression_span_deg >= 10.0):
            raise ParameterError(f'regression_span_deg must be 0 or between 10 and 90 deg, '
                                 f'got {self.regression_span_deg}')
        if not self.conditions:
            raise ParameterError('need at least one training condition')
        for name, (low, high) in VARIETY_BOUNDS.items():
            value = getattr(self, name)
            if value in ((), None):
                object.__setattr__(self, name, ())
                continue
            try:
                pair = tuple(float(v) for v in value)
            except (TypeError, ValueError):
                pair = ()
            if len(pair) != 2 or not low <= pair[0] <= pair[1] <= high:
                raise ParameterError(f'{name} must be () or (lo, hi) with {low} <= lo <= hi '
                                     f'<= {high}, got {value!r}')
            object.__setattr__(self, name, pair)

    @property
    def randomizes_room_pose(self) -> bool:
        """Return whether room renders draw a head yaw and position."""
        return (self.room_default_pose_fraction < 1.0
                and (self.room_yaw_range_deg > 0.0 or self.room_position_jitter_m > 0.0
                     or self.room_size_jitter > 0.0 or bool(self.room_size_range_m)
                     or bool(self.room_rt60_range_s) or bool(self.distance_range_m)
                     or self.wall_talker_fraction > 0.0))

    def angles_deg(self) -> npt.NDArray[np.float64]:
        """Return the trained azimuths (deg), ascending."""
        step = self.angle_step_deg
        if self.full_circle:
            return np.arange(-180.0, 180.0 - step / 2, step)
        return np.arange(-90.0, 90.0 + step / 2, step)

    def to_dict(self) -> dict:
        """Return a JSON-ready description."""
        data = asdict(self)
        data['conditions'] = [dict(c) for c in self.conditions]
        return data
