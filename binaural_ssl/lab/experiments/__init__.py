"""
The paper's experiments as commands: ``binaural-ssl experiment <name>``.

- ``listening_angle``: the optimal listening angle for speech recognition (Sec. IV-A, Figs. 8
  and 9): SER and phoneme distance by loudspeaker angle for each ear, their average and the
  louder ear, on a Soundman-like and an iCub-like head; prints the listening offset.
- ``dynamic_ssl``: dynamic SSL in the closed loop with the simulated neck (Sec. IV-B, Figs. 10
  and 11): localization error by SSL iteration, iterations to converge, accumulated error.
- ``ear_policy``: the system-level claim end to end over DDS: the real nodes with a talker at
  the 13 positions, head still (both ears averaged, or the louder ear), tracking or listening;
  sentences right, false accepts and time to the sentence per policy, and Fig. 10 over DDS.

Each writes a CSV of every trial, a summary JSON and a PNG figure to
``out/experiments/<name>/`` and has a quick mode (a few minutes on 2 cores) and a full mode.
"""

EXPERIMENTS = {
    'listening-angle': 'listening_angle',
    'dynamic-ssl': 'dynamic_ssl',
    'ear-policy': 'ear_policy',
}
"""Command name -> module of ``binaural_ssl.lab.experiments``."""
