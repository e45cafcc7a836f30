# A head that turns toward a talker, then a talker that walks around it. Utterance 1 comes
# from +60 deg while the head turns from 0 to +60 deg (between 1.0 and 2.0 s, 60 deg/s);
# utterance 2 walks from +60 to -30 deg while the head holds; then the head turns to -30 deg
# and utterance 3 comes from there (now straight ahead). Free field, no ego noise.
name: turning_head
sample_rate_hz: 16000
seed: 2
room: null
speech_db_spl: 60
head_yaw_deg: [[0.0, 0.0], [1.0, 0.0], [2.0, 60.0], [4.5, 60.0], [6.0, -30.0]]
utterances:
  - {text: show me the red box, voice: flite_awb, start_s: 0.6, azimuth_deg: 60}
  - {text: give the cup to my mother, voice: flite_slt, pause_s: 0.7, azimuth_deg: 60,
     to_azimuth_deg: -30}
  - {text: go to the living room, voice: flite_kal, start_s: 6.2, azimuth_deg: -30}
