name: shape_heterogeneous
description: >-
  Position-based control against the proposed PI + robust controller on a heterogeneous
  object (the right half 2x or 4x stiffer, unknown to the model), on an ellipse and a square;
  both controllers run side by side in each run.
scenario: shape_heterogeneous
grid:
  deformable_sim.regions:
    - [{kind: half_plane, normal: [1.0, 0.0], offset: 0.0, stiffness_scale: 2.0}]
    - [{kind: half_plane, normal: [1.0, 0.0], offset: 0.0, stiffness_scale: 4.0}]
  shape_planner.desired_shape:
    - {kind: ellipse, a: 0.06, b: 0.04}
    - {kind: square, side: 0.0886}
metrics: [position_based.rms_error_final_rel, proposed.rms_error_final_rel, proposed.peak_finger_force_n]
