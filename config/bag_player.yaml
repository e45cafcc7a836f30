# Parameters of binaural_ssl.nodes.bag_player (python -m binaural_ssl.nodes.bag_player, or
# `binaural-ssl bag play BAG`). `bag` is normally given on the command line: -p bag:=DIR.
# `topics` and `wait_topics` (string arrays) are unset by default: all topics.
bag_player:
  ros__parameters:
    rate: 1.0                # playback speed factor (0.01..100)
    loop: false              # start again at the end of the bag
    paused: false            # runtime: true holds playback; set false to (re)start
    publish_clock: true      # publish /clock (rosgraph_msgs/Clock) with the bag time
    clock_rate_hz: 100.0     # /clock rate between messages (0: only at message times)
    wait_for_subscribers: 0  # before playing, wait for this many subscribers per topic
    wait_timeout_s: 0.0      # give up waiting after this long (0: wait forever)
    qos: reliable            # reliable: offer RELIABLE everywhere; recorded: the bag's QoS
    publish_mode: raw        # raw: publish the recorded CDR bytes; convert: deserialize first
