# The talker changes loudspeaker between utterances (the paper's VR lab, Sec. III-B): three
# sentences from loudspeakers 9, 3 and 6 (azimuth +45, -45, 0 deg), 1 s pauses, a still head,
# a damped room (RT60 0.3 s), the iCub's fan at 60 dB SPL and speech at 80 dB SPL.
# Every sentence is in binaural_ssl/data/utterances/, so this renders without TTS.
name: loudspeaker_change
sample_rate_hz: 16000
seed: 1
room: {rt60_s: 0.3, size_m: [6.0, 5.0, 3.0]}
ego_noise_db_spl: 60
speech_db_spl: 80
head_yaw_deg: 0
tail_s: 1.0
utterances:
  - {text: pick up the red ball, voice: flite_kal, start_s: 0.5, loudspeaker: 9}
  - {text: put the ball on the table, voice: flite_slt, pause_s: 1.0, loudspeaker: 3}
  - {text: go to the garage, voice: flite_awb, pause_s: 1.0, loudspeaker: 6}
