# virtual_room_node parameters (virtual_room_node --ros-args --params-file config/virtual_room_node.yaml).
virtual_room_node:
  ros__parameters:
    sample_rate_hz: 16000
    chunk_frames: 1024           # frames per /audio/stereo message (64 ms)
    loudspeakers_deg: [-90.0, -75.0, -60.0, -45.0, -30.0, -15.0, 0.0, 15.0, 30.0, 45.0, 60.0, 75.0, 90.0]
    speaker_sequence: [6, 2, 10, 4, 8]   # indices into loudspeakers_deg: 0, -60, +60, -30, +30 deg
    utterances_per_speaker: 2
    sentences: ['']              # [''] = the shipped pre-synthesized utterances
    voices: ['']                 # [''] = all TTS voices (only used with sentences)
    gap_s: 1.5                   # silence between utterances (s)
    start_delay_s: 2.0           # noise only before the first utterance (s)
    loop: false
    speech_db_spl: 60.0
    ego_noise_db_spl: 45.0       # fan noise in the head; 0 = none
    rt60_s: 0.3                  # reverberation; 0 = anechoic
    noise_source_azimuth_deg: .nan   # a steady external noise source (world deg); .nan = none
    noise_source_db_spl: 55.0    # its level at the head centre
    noise_source_distance_m: 2.0
    head: kemar
    joint_name: neck_yaw
    seed: 0
    speed: 1.0                   # multiple of real time (wall clock)
    min_subscribers: 0           # wait for this many /audio/stereo subscribers before starting
