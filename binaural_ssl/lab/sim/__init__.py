"""
The binaural scene simulator (pure Python, no rclpy): the paper's virtual-reality lab.

A measured head (``head``), levels in dB SPL (``levels``), a cooling fan in the head
(``noise``), a room with reverberation (``room``), offline TTS voices (``tts``), one-shot
rendering (``render``), block-wise rendering that follows the head's yaw (``streaming``) and
time-varying scenes described in YAML (``scene``), Sec. III-B of the paper.
"""
