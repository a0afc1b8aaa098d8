# Every needle node but the simulated actuator (which drives /clock) follows sim time.
/**:
  ros__parameters:
    use_sim_time: true
