# deformable_sim parameters (pliant_nodes/deformable_sim.py, pliant_core/deformable/config.py).
# Units: SI. Every parameter is declared with its range; out of range → the node refuses to start.
/**:
  ros__parameters:
    # node
    publish_rate_hz: 50.0        # Hz, object and finger state
    marker_rate_hz: 10.0         # Hz, MarkerArray for RViz/Foxglove (0 = none)
    real_time_factor: 1.0        # sim seconds per wall second (0.01–1000)
    publish_clock: true          # publish /clock and stamp with sim time
    frame_id: world
    # only the finger controllers may command the fingers (fnmatch patterns); while another node
    # publishes on fingers/command every command is refused and the fingers hold still
    commanders: "/finger_controller,/finger_*/finger_controller"
    # only the orchestrator may reset, pause or resume the simulation (ready.call: sim_resume)
    service_clients: /pliant_orchestrator
    # lockstep (opt-in): sim time waits while it runs more than this ahead of a finger's newest
    # command (its stamp is the measurement it answers), so a slow machine slows the run instead
    # of delaying the control loop; 0 = free running at real_time_factor, as hardware is
    lockstep_max_lag_s: 0.0      # s (e.g. 0.03: above a 100 Hz controller's period + one publish interval)
    lockstep_release_s: 3.0      # s of wall time; a silent source is then no longer waited for
    # object: a disc of 5 cm radius, 36 boundary points
    radius: 0.05                 # m
    n_boundary: 36
    rings: 0                     # 0 = about n_boundary / 2π rings
    stiffness: 50.0              # N/m per spring
    damping: 0.1                 # N·s/m per spring
    total_mass: 0.5              # kg
    ground_damping: 0.05         # N·s/m per point
    maxwell_stiffness: 0.0       # N/m, 0 = no rheological branch
    dt: 0.004                    # s (the node refuses an unstable dt and names the limit)
    integrator: semi_implicit    # or implicit
    # fingers
    n_fingers: 36
    finger_mode: attached        # or pushing
    finger_mass: 0.05            # kg
    finger_force_limit: 10.0     # N
    finger_speed_limit: 0.2      # m/s
    command_timeout_s: 0.5       # s; then the finger holds its position
    target_point: [0.0, 0.0]     # m
