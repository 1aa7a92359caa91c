# Safety settings of the ROS graph (docs/safety.md): boundary checks, watchdogs, the safe
# reaction and the bumpless re-entry. Read by the nodes only (the in-process `auv-nacfb sim`
# has no message boundary); the defaults are the documented ones of core/safety.py.
/**:
  ros__parameters:
    safety:
      input_timeout: 0.5          # s: no valid odometry/path error this long -> safe command
      command_timeout: 0.2        # s: plant/driver applies zero without a fresh wrench_cmd
      max_step_timeouts: 5        # lockstep: consecutive step timeouts before plant_sim gives up
      max_elapsed: 0.1            # s: cap of the time one controller step integrates over
      future_tolerance: 0.5       # s: inputs stamped further ahead of the node clock are refused
      quaternion_tolerance: 0.01  # | |q| - 1 | renormalised up to this, refused beyond
      max_abs_position: 100000.0  # m: plausibility envelope |x|, |y|, |z|
      max_speed: 10.0             # m/s: |(u, v, w)|
      max_angular_rate: 5.0       # rad/s: |q|, |r|
      restart_rate_limit: 2.0     # 1/s: re-entry rate limit, fraction of 2 tau_max per second
      diagnostics_period: 1.0     # s: /diagnostics of every node
      log_throttle: 5.0           # s: one log line per refusal cause per this
