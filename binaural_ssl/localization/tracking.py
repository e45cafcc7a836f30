"""
Time integration: a Bayesian (histogram) filter over the azimuth bins with a motion model.

The paper leaves a "probabilistic framework" for dynamic scenes as future work; this is one.
The belief over the ``K`` bins is predicted with a Gaussian random-walk kernel whose width is
the largest expected angular speed times the hop, mixed with a small uniform jump probability
(a new talker may appear anywhere), then multiplied by the window's posterior (the classifier
was trained with a uniform prior, so its posterior is proportional to the likelihood).
Inactive windows only predict.
"""

import numpy as np
import numpy.typing as npt


class BinTracker:
    """Histogram filter over azimuth bins."""

    def __init__(self, bin_centres_deg: npt.NDArray[np.float64], *, full_circle: bool,
                 speed_deg_s: float, hop_s: float, jump_probability: float) -> None:
        """Build the motion kernel for one hop."""
        centres = np.asarray(bin_centres_deg, dtype=np.float64)
        diff = centres[:, None] - centres[None, :]
        if full_circle:
            diff = (diff + 180.0) % 360.0 - 180.0
        spacing = float(np.min(np.diff(np.sort(centres)))) if centres.size > 1 else 1.0
        sigma = max(speed_deg_s * hop_s, 0.5 * spacing)
        kernel = np.exp(-0.5 * (diff / sigma) ** 2)
        kernel /= kernel.sum(axis=0, keepdims=True)        # columns: from-bin distributions
        n = centres.size
        self.transition = (1.0 - jump_probability) * kernel + jump_probability / n
        self.reset()

    def reset(self) -> None:
        """Return to the uniform belief."""
        n = self.transition.shape[0]
        self.belief = np.full(n, 1.0 / n)

    def predict(self) -> npt.NDArray[np.float64]:
        """Apply the motion model; return the predicted belief, shape (K,)."""
        self.belief = self.transition @ self.belief
        return self.belief

    def update(self, posterior: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        """Predict, then fold in a window posterior of shape (K,); return the new belief."""
        prior = self.predict()
        belief = prior * np.maximum(np.asarray(posterior, dtype=np.float64), 1e-12)
        self.belief = belief / belief.sum()
        return self.belief
