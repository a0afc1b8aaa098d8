# The object of the shape-control scenarios (read by deformable_sim, shape_planner and
# finger_controller alike, so the controller's model describes the same object).
# Units: SI. See README "Node parameters" for every parameter and its range.
/**:
  ros__parameters:
    radius: 0.05              # m
    n_boundary: 36
    stiffness: 50.0           # N/m per spring (the simulator's; the controller scales it by model_stiffness_scale)
    damping: 0.1              # N·s/m
    total_mass: 0.5           # kg
    ground_damping: 0.05      # N·s/m per point
    dt: 0.004                 # s
    n_fingers: 36             # one finger on every boundary point
    finger_mode: attached
    finger_mass: 0.2          # kg (with the 100 Hz control loop: ω·T ≈ 0.35)
    finger_force_limit: 10.0  # N
    finger_speed_limit: 0.2   # m/s
    command_timeout_s: 0.5    # s
