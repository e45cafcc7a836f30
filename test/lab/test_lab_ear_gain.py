"""The shipped ear gain table is what the lab's generator makes from the KEMAR."""

import json

from binaural_ssl.control.listening import GAIN_DIR, load_ear_gain
from binaural_ssl.lab.ear_gain import ear_gain_table
import numpy as np
import pytest

pytestmark = pytest.mark.slow


def test_the_shipped_kemar_table_is_reproduced():
    shipped = json.loads((GAIN_DIR / 'kemar.json').read_text())
    made = ear_gain_table('kemar', step_deg=shipped['azimuths_deg'][1] -
                          shipped['azimuths_deg'][0])
    np.testing.assert_allclose(made['azimuths_deg'], shipped['azimuths_deg'])
    np.testing.assert_allclose(made['left_db'], shipped['left_db'], atol=0.01)
    gain = load_ear_gain('kemar')
    # The pinna: the left ear's best angle lies 30-90 deg to its side (Sec. IV-A).
    best = gain.azimuths_deg[int(np.argmax(gain.left_db))]
    assert 30.0 <= best <= 90.0
