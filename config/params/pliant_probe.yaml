# Parameters of the diagnostic probe node (pliant_nodes/probe.py).
/**:
  ros__parameters:
    rate_hz: 10.0          # heartbeat rate, Hz (0.1–1000)
    complete_after_s: 0.0  # report completion after this node-clock time, s (0 = never)
    exit_after_s: 0.0      # exit on its own after, s (0 = never)
    exit_code: 0           # exit code used with exit_after_s
