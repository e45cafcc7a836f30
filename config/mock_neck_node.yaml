# mock_neck_node: a simulated neck yaw joint for tests and demos.
mock_neck_node:
  ros__parameters:
    joint_name: neck_yaw
    rate_hz: 100.0                # /joint_states rate
    initial_yaw_deg: 0.0          # start offsets of the integration tests: 0, +-30, +-60, +-90
    yaw_min_deg: -90.0
    yaw_max_deg: 90.0
    max_velocity_deg_s: 90.0
    max_acceleration_deg_s2: 360.0
    latency_s: 0.02               # command -> motion delay
    encoder_noise_deg: 0.1        # standard deviation of the reported yaw
    seed: 0
    publish_joint_states: true    # false: silence /joint_states (fault tests)
