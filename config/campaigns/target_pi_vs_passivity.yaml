name: target_pi_vs_passivity
description: >-
  Moving the internal target with three pushing fingers, PI against passivity-based control,
  over seeded goals (direction uniform, 8-20 mm away), on a homogeneous object and on one
  whose right half is 4x stiffer.
scenario: target_point
grid:
  finger_controller.target_control: [pi, passivity]
  deformable_sim.regions:
    - []
    - [{kind: half_plane, normal: [1.0, 0.0], offset: 0.0, stiffness_scale: 4.0}]
draws:
  target_planner.goal: {circle: {radius: [0.008, 0.02]}}
repeats: 6
seed: 0
metrics: [target_error_final_m, time_to_1mm_s, path_deviation_max_m, min_observer_energy_j]
