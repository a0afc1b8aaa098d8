# The object of the target-point scenarios (read by deformable_sim; the target_planner plans
# on the measured boundary). Units: SI. See README "Node parameters".
/**:
  ros__parameters:
    radius: 0.05              # m
    n_boundary: 36
    stiffness: 50.0           # N/m per spring
    damping: 0.1              # N·s/m
    total_mass: 0.5           # kg
    ground_damping: 0.05      # N·s/m per point
    dt: 0.002                 # s (the pushing contacts, 300 N/m on 0.05 kg fingers, need < 4 ms)
    n_fingers: 0              # no fingers until the planner places three (fingers/placement)
    finger_mode: pushing      # unilateral contacts: a finger can only push
    finger_mass: 0.05         # kg
    finger_force_limit: 10.0  # N
    finger_contact_stiffness: 300.0   # N/m
    command_timeout_s: 0.5    # s; then a finger holds its position
    target_point: [0.0, 0.0]  # m, the internal point to move (starts at the centre)
