# target_planner and the three finger controllers of the target-point scenarios.
/**:
  ros__parameters:
    use_sim_time: true
    # target_planner
    goal: [0.012, 0.009]      # m: 15 mm from the centre, 30 % of the radius
    speed: 0.01               # m/s along the line
    settle_s: 0.3             # s between placement and the start of the motion
    task_duration_s: 8.0      # s of sim time after the motion starts (the DDS loop converges more slowly than lockstep)
    reference_rate_hz: 100.0  # Hz
    # target_finger_controller (nodes named finger_controller)
    target_control: pi        # pi | passivity
    control_rate_hz: 100.0    # Hz
    target_kp: 25.0           # N/m
    target_ki: 50.0           # N/(m·s)
    target_kd: 0.0            # N·s/m
    preload: 0.02             # N, least push of each finger (more squeezes the soft object off its line)
    velocity_floor: 0.0001    # m/s
    damping_cap: 200.0        # N·s/m
