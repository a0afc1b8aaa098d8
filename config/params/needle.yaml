# The needle-insertion scenario's devices, filter and controller (one file, /** for every
# node: each declares only its own parameters). Units: SI; see README "Node parameters".
/**:
  ros__parameters:
    entry_position: [0.0, 0.0, 0.0]     # m, tip at the start
    entry_orientation: [0.0, 0.0, 0.0]  # rad (α, β, γ): heading +z
    max_rotation_speed: 6.283     # rad/s: the stage's limit, and the controller's largest command
    # magnetic_tracker (backend sim)
    sigma: 0.0005                 # m (NDI Aurora class)
    dropout_probability: 0.02
    latency_s: 0.01               # s
    # needle_ekf and needle_controller: the curvature they believe (20 % low)
    curvature: 8.0                # 1/m
    measurement_sigma: 0.0005     # m
    q_position: 0.00003           # m/√s
    q_angle: 0.003                # rad/√s
    # needle_controller
    insertion_speed: 0.005        # m/s
    max_insertion: 0.15           # m
    start_delay_s: 2.0            # s at rest with a live estimate before inserting (a recorder gets every stream)
    # needle_target
    target: [0.006, -0.008, 0.08] # m
    drift: [0.0, 0.0, 0.0]        # m/s

# The actuator's own keys: rate_hz and publish_rate_hz are also the tracker's and the target's
# parameter names, so under /** they would set those nodes' rates too.
needle_actuator:
  ros__parameters:
    true_curvature: 10.0          # 1/m (radius 100 mm): the needle in this tissue
    commanders: /needle_controller  # the only node that may publish needle/command
    travel: 0.2                   # m
    max_speed: 0.01               # m/s
    max_accel: 0.05               # m/s²
    command_timeout_s: 0.3        # s
    rate_hz: 200.0                # Hz, integration
    publish_rate_hz: 100.0        # Hz, joint states, ground truth, /clock
    lockstep_max_lag_s: 0.0       # s, opt-in (e.g. 0.1): sim time waits while it runs this far ahead of
                                  # the controller's clock (its commands' stamps); 0 = free running
