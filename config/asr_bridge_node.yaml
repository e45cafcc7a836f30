# asr_bridge_node parameters (asr_bridge_node --ros-args --params-file config/asr_bridge_node.yaml).
asr_bridge_node:
  ros__parameters:
    sample_rate_hz: 16000      # rate of /audio/stereo; resampled to 16 kHz for the recognizer
    domain_path: ''            # '' = config/domain_sentences.txt (the 185-sentence domain)
    channel: louder            # ear selection: louder | left | right | mix | ssl
    engine: whisper            # domain-independent recognizer: whisper | pocketsphinx
    whisper_model_path: ''     # '' = the shipped Whisper tiny.en; or a CTranslate2 Whisper folder
    nbest: 10                  # N-best hypotheses passed to the DOCKS matcher
    queue_size: 4              # utterances waiting for recognition; beyond: 'dropped' results
    azimuth_max_age_s: 3.0     # ssl channel: newest /ssl/azimuth must be at most this old (s)
    early_end_pause_s: 0.15    # recognize after this short pause and end there if safe (s; 0 = off)
    early_end_min_margin: 0.15 # early end: smallest N-best margin (nat per token)
    partial_every_s: 0.0       # /asr/partial also every this many s of speech (0 = at pauses only)
    shutdown_timeout_s: 1.0    # on SIGINT, wait this long for pending results (replay.py
                               # --exit-with-bag: 30); the rest get 'dropped'
