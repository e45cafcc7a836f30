# ssl_node parameters (ssl_node --ros-args --params-file config/ssl_node.yaml).
ssl_node:
  ros__parameters:
    sample_rate_hz: 16000      # rate of /audio/stereo; resampled to the model's rate if different
    model_path: ''             # '' = the shipped default KEMAR model
    window_s: 0.5              # analysis window (s)
    hop_s: 0.25                # hop between windows = one SSL iteration (s)
    activity_db: 3.5           # activity gate: dB over the noise floor for a window to count
    tracking: false            # temporal smoothing in the localizer
    noise_every: 0             # every Nth speech-pause window -> /ssl/noise_azimuth; 0 = off
    channel_snr_db: 0.0        # drop channels this close to the noise floor; 0 = off
    head_frame: head_link      # frame_id of /ssl/azimuth
    min_confidence: 0.0        # windows less confident than this are not published (0 = all)
    max_gap_s: 1.0             # audio this far behind the clock = a gap: re-anchor, reset
