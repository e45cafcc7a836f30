# audio_capture_node parameters (audio_capture_node --ros-args --params-file <this file>).
audio_capture_node:
  ros__parameters:
    source: device             # device (a sound card through PortAudio) | file (real-time playback)
    device: ''                 # PortAudio input: an index or part of its name; '' = the default
    file: ''                   # source file: a stereo wav/flac played at its own pace
    loop: false                # source file: start again at its end
    sample_rate_hz: 16000      # capture rate (a file, or a card that cannot record it, is resampled)
    chunk_s: 0.064             # audio per /audio/stereo message (10-500 ms)
    wait_subscriber_s: 10.0    # source file: longest wait for a subscriber before playing (0 = at once)
