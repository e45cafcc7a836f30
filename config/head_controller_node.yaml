# head_controller_node: track / listen / hold (docs/interfaces.md). Every parameter except
# joint_name, status_rate_hz and history_s can be changed at run time
# (ros2 param set /head_controller_node mode listen, or teleop --mode listen).
head_controller_node:
  ros__parameters:
    mode: track                   # track | listen | hold
    listening_offset_deg: 50.0    # talker this far off the nose in listen mode (Sec. IV-A);
                                  # inside the best-offset interval of `binaural-ssl experiment
                                  # listening-angle --full` (docs/results.md, 'Optimal
                                  # listening angle')
    listening_policy: offset      # offset | snr: the yaw of the best predicted better-ear SNR
    noise_azimuth_deg: .nan       # world azimuth of a noise source; .nan = none known (then
                                  # measured, when ssl_node has noise_every)
    noise_exclusion_deg: 0.0      # drop estimates this close (lateral) to that source; 0 = off
    snr_hysteresis_db: 1.0        # snr: move only for this much more predicted SNR
    preferred_ear: auto           # auto | left | right
    yaw_min_deg: -90.0
    yaw_max_deg: 90.0
    max_velocity_deg_s: 60.0      # times each trajectory (time_from_start)
    dead_band_deg: 5.0            # smaller errors are not corrected; the lock criterion
    reacquire_deg: 25.0           # talker moved this far (world) ...
    reacquire_count: 2            # ... in this many consecutive estimates: re-acquire
    gain: 1.0                     # fraction of the estimate turned per SSL iteration
    max_std_deg: 45.0             # drop estimates with a larger standard deviation
    explore_step_deg: 20.0        # exploratory turn telling front from back; 0 = off
    max_sweep_deg: 5.0            # drop estimates whose window saw the neck move more
    ssl_window_s: 0.5             # must match ssl_node's window_s
    min_move_duration_s: 0.1
    joint_state_timeout_s: 0.5    # watchdog: hold still without fresh /joint_states
    ssl_timeout_s: 5.0            # watchdog: report no_ssl
    joint_name: neck_yaw
    status_rate_hz: 2.0
    history_s: 5.0
