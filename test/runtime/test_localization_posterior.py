"""Tests of the posterior summary: sub-bin azimuth, variance, front/back flag, soft targets."""

from binaural_ssl.localization import Localizer, summarize_posterior
from binaural_ssl.localization.features import FeatureSpec
from binaural_ssl.localization.training import Dataset, fit_model, soft_target
import numpy as np
import pytest

FRONT = np.arange(-90.0, 91.0, 15.0)
CIRCLE = np.arange(-180.0, 180.0, 15.0)


def test_sub_bin_azimuth_interpolates_between_bins():
    """Mass split 3:1 between 0 and 15 deg gives 3.75 deg; one-hot gives the bin centre."""
    post = np.zeros(13)
    post[6], post[7] = 0.75, 0.25
    azimuth, confidence, variance = summarize_posterior(post, centres_deg=FRONT,
                                                        full_circle=False)
    assert azimuth == pytest.approx(3.75)
    assert confidence == pytest.approx(0.75)
    assert variance == pytest.approx(0.75 * 3.75 ** 2 + 0.25 * 11.25 ** 2 + 1.0)
    one_hot = np.eye(13)[0]
    assert summarize_posterior(one_hot, centres_deg=FRONT, full_circle=False)[0] == -90.0


def test_full_circle_wraps_at_the_back():
    """Mass on 165 and -180 deg averages across the wrap, to 172.5 deg (never near 0)."""
    post = np.zeros(24)
    post[23], post[0] = 0.5, 0.5
    azimuth, _, variance = summarize_posterior(post, centres_deg=CIRCLE, full_circle=True)
    assert azimuth == pytest.approx(172.5)
    assert variance < 100.0


def test_soft_targets_split_between_neighbours():
    """Off-grid targets split linearly; the centroid of the target recovers the azimuth."""
    target = soft_target(20.0, FRONT, full_circle=False)
    assert target[7] == pytest.approx(2 / 3) and target[8] == pytest.approx(1 / 3)
    assert summarize_posterior(target, centres_deg=FRONT, full_circle=False)[0] == \
        pytest.approx(20.0)
    wrap = soft_target(172.5, CIRCLE, full_circle=True)
    assert wrap[23] == pytest.approx(0.5) and wrap[0] == pytest.approx(0.5)


@pytest.fixture(scope='module')
def circle_localizer():
    """Build a full-circle localizer from a tiny synthetic training set (fast)."""
    rng = np.random.default_rng(5)
    spec = FeatureSpec()
    n = 24 * 3
    labels = np.repeat(np.arange(24), 3)
    s = rng.poisson(3.0, size=(n, spec.n_channels, spec.n_neurons)).astype(float)
    data = Dataset(s_mso=s, s_lso=s, targets=np.eye(24)[labels], on_grid=np.ones(n, bool),
                   angles_deg=CIRCLE, spec=spec, window_s=0.5, full_circle=True)
    return Localizer(fit_model(data, epochs=1, seed=0))


def test_front_back_ambiguity_is_flagged_not_mirrored(circle_localizer):
    """Comparable mass at 30 and its mirror 150 deg is flagged; a clear rear peak is not."""
    loc = circle_localizer
    both = np.full(24, 0.01)
    both[list(CIRCLE).index(30.0)] = 0.5
    both[list(CIRCLE).index(150.0)] = 0.4
    both /= both.sum()
    assert loc._ambiguous(30.0, both)
    rear = np.full(24, 0.01)
    rear[list(CIRCLE).index(150.0)] = 0.9
    rear /= rear.sum()
    azimuth = summarize_posterior(rear, centres_deg=CIRCLE, full_circle=True)[0]
    assert azimuth == pytest.approx(150.0, abs=1.0)
    assert not loc._ambiguous(azimuth, rear)
    assert not loc._ambiguous(90.0, both)     # +-90 deg is its own mirror
