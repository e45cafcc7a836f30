# audio_common_relay: audio_common's audio messages -> /audio/stereo (docs/interfaces.md).
audio_common_relay:
  ros__parameters:
    # AudioDataStamped (ros-drivers/audio_common, with AudioInfo on audio_info) or
    # AudioStamped (mgonzs13/audio_common)
    input: AudioDataStamped
    # rate of the audio (Hz); the messages must say the same; give it to ssl_node and
    # asr_bridge_node too (robot.py: --param ssl_node:sample_rate_hz:=R --param
    # asr_bridge_node:sample_rate_hz:=R; replay.py takes a bag's from the bag)
    sample_rate_hz: 16000
    # subscribe to the driver only once /audio/stereo has this many subscribers
    min_subscribers: 0
