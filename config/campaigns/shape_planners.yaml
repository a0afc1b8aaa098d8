name: shape_planners
description: >-
  The three shape planners against a wrong model of the object: the planners' and
  controllers' model stiffness 30 % low to 30 % high, on an ellipse and a square.
scenario: shape_ellipse
grid:
  shape_planner.planner: [optimization, estimation, shortest_distance]
  shape_planner.model_stiffness_scale,finger_controller.model_stiffness_scale: [0.7, 1.0, 1.3]
  shape_planner.desired_shape:
    - {kind: ellipse, a: 0.06, b: 0.04}
    - {kind: square, side: 0.0886}
metrics: [rms_error_final_rel, finger_travel_m, peak_finger_force_n]
