"""
The nodes' topic names and QoS profiles, in one place (docs/interfaces.md).

Names are relative: in the root namespace they resolve to the absolute names of the contract
(``audio/stereo`` -> ``/audio/stereo``), and a lab with two heads can start each set of nodes
in a namespace of its own (``--ros-args -r __ns:=/left_head``). Remapping works on the
resolved names as before (``-r /audio/stereo:=/mic/stereo``).

Each profile says why it is what it is; a publisher and its subscribers are matched by their
profiles, so a node never builds one of its own.
"""

from rclpy.qos import (DurabilityPolicy, HistoryPolicy, qos_profile_sensor_data, QoSProfile,
                       ReliabilityPolicy)

AUDIO = 'audio/stereo'
SSL_AZIMUTH = 'ssl/azimuth'
SSL_POSTERIOR = 'ssl/posterior'
SSL_MARKER = 'ssl/marker'
# Where the steady noise comes from, from windows of the speech pauses (ssl_node noise_every).
SSL_NOISE_AZIMUTH = 'ssl/noise_azimuth'
JOINT_STATES = 'joint_states'
JOINT_TRAJECTORY = 'head_controller/joint_trajectory'
HEAD_STATUS = 'head_controller/status'
HEAD_GOAL = 'head/goal'
# RViz's "2D Goal Pose" tool publishes here; the head controller takes it as a head goal.
RVIZ_GOAL = 'goal_pose'
ASR_SENTENCE = 'asr/sentence'
ASR_RESULT = 'asr/result'
ASR_STATUS = 'asr/status'
# The ASR bridge's services (std_srvs): mute/unmute (SetBool), re-read domain_path (Trigger).
ASR_MUTE = 'asr/mute'
ASR_RELOAD_DOMAIN = 'asr/reload_domain'
ASR_PARTIAL = 'asr/partial'
SCENE_AZIMUTH = 'scene/source_azimuth'
SCENE_UTTERANCE = 'scene/utterance'
SCENE_NOISE_AZIMUTH = 'scene/noise_azimuth'
# audio_common's topics, as its capture nodes name them (audio_common_relay reads them):
# ros-drivers' AudioDataStamped and AudioInfo, mgonzs13's AudioStamped.
AUDIO_COMMON_STAMPED = 'audio_stamped'
AUDIO_COMMON_INFO = 'audio_info'
AUDIO_COMMON_AUDIO = 'audio'
# Each node's latched ready state (std_msgs/Bool, STATUS_QOS): the bag player waits for it.
READY = '~/ready'


def _keep_last(depth: int, reliability: ReliabilityPolicy, *,
               latched: bool = False) -> QoSProfile:
    return QoSProfile(reliability=reliability, history=HistoryPolicy.KEEP_LAST, depth=depth,
                      **({'durability': DurabilityPolicy.TRANSIENT_LOCAL} if latched else {}))


# Audio in: best effort as qos_profile_sensor_data (a late chunk is worth nothing), but a
# deeper queue (50 chunks, ~3 s) so that a burst (bag replay, a busy machine) is not dropped.
AUDIO_QOS = _keep_last(50, qos_profile_sensor_data.reliability)
# audio_common's AudioInfo (ros-drivers): best effort matches its reliable publisher (depth 1,
# every 5 s) and any other; only the latest matters.
AUDIO_INFO_QOS = _keep_last(1, ReliabilityPolicy.BEST_EFFORT)
# Audio out (virtual room, audio_common relay): reliable with room for ~3 s, so both
# best-effort (sensor data) subscribers and reliable ones (a bag recorder) can listen; a slow
# reader does not stall it.
AUDIO_OUT_QOS = _keep_last(50, ReliabilityPolicy.RELIABLE)
# Estimates: reliable, small depth (a few per second; each one is an SSL iteration).
ESTIMATE_QOS = _keep_last(10, ReliabilityPolicy.RELIABLE)
# Joint states in: best effort like any sensor stream at 50-1000 Hz (the newest sample
# matters); a reliable publisher (the mock neck's, most drivers') matches it too. 50 deep:
# the head controller takes them in batches every 50 ms, which at 1 kHz is 50 messages.
JOINT_STATE_QOS = _keep_last(50, ReliabilityPolicy.BEST_EFFORT)
# Joint states out (mock neck): reliable, as joint_state_broadcaster offers them; matches
# best-effort and reliable subscribers.
JOINT_STATE_OUT_QOS = _keep_last(10, ReliabilityPolicy.RELIABLE)
# Commands and goals: reliable with a small depth (a lost command leaves the head astray).
COMMAND_QOS = _keep_last(5, ReliabilityPolicy.RELIABLE)
# Status: reliable and latched, so a late subscriber (the teleop) sees the state at once.
STATUS_QOS = _keep_last(1, ReliabilityPolicy.RELIABLE, latched=True)
# Ground truth: reliable, a few per utterance; latched, so that an evaluator whose discovery
# finishes after the first sentence started (0.1-2.5 s) still gets its truth.
TRUTH_QOS = _keep_last(20, ReliabilityPolicy.RELIABLE, latched=True)
# Recognition results: reliable with a deeper queue (one per utterance; none may be lost).
RESULT_QOS = _keep_last(50, ReliabilityPolicy.RELIABLE)
