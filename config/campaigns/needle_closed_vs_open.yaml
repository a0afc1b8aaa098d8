name: needle_closed_vs_open
description: >-
  Needle steering with feedback (EKF + controller) against the same inputs replayed without
  it (tip_error_open_loop_m), over seeded targets 70-100 mm deep, the believed curvature 20 %
  low, right or 20 % high (the needle's is 10 1/m), tracker noise 0.5 or 1 mm and 0 or 30 %
  of the samples lost.
scenario: needle_insertion
grid:
  needle_ekf.curvature,needle_controller.curvature: [8.0, 10.0, 12.0]
  magnetic_tracker.sigma: [0.0005, 0.001]
  magnetic_tracker.dropout_fraction: [0.0, 0.3]
draws:
  needle_target.target: {box: {low: [-0.008, -0.008, 0.07], high: [0.008, 0.008, 0.1]}}
  magnetic_tracker.seed: {seed: 1000}
repeats: 3
seed: 0
metrics: [tip_error_m, tip_error_open_loop_m, ekf_position_rmse_m, nees_mean, tracker_lost_fraction]
