# Shape planner and finger controller of the shape-control scenarios.
/**:
  ros__parameters:
    use_sim_time: true
    planner: optimization                 # optimization | estimation | shortest_distance
    desired_shape: '{"kind": "ellipse", "a": 0.06, "b": 0.04}'   # JSON, m
    plan_rate_hz: 10.0                    # Hz
    task_duration_s: 10.0                 # s of sim time, then the task reports completion
    max_contact_displacement: 0.03        # m
    model_stiffness_scale: 1.3            # the controller's model is 30 % too stiff
    control_mode: robust                  # pi | pd | robust | position
    control_rate_hz: 100.0                # Hz
    # Finger gains: stable with commands up to 25 ms behind their state (the latency goal is two
    # control periods, 20 ms); the gains used before (kp 150, kd 6, ki 300, rho 0.2, epsilon 0.001)
    # rang from 15 ms on.
    kp: 60.0                              # N/m
    ki: 150.0                             # N/(m·s)
    kd: 3.0                               # N·s/m
    rho: 0.05                             # N, robust term
    epsilon: 0.002                        # m, boundary layer
    feedforward: true
