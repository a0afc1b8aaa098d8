description: Circle → ellipse (120 × 80 mm), 36 fingers, optimization planner, PI + robust control, model stiffness +30 %
nodes:
  - name: deformable_sim
    package: pliant_nodes
    executable: deformable_sim
    params_files: [params/deformable_sim.yaml, params/shape_object.yaml]
    parameters:
      start_paused: true
      publish_rate_hz: 100.0
  - name: shape_planner
    package: pliant_nodes
    executable: shape_planner
    params_files: [params/shape_object.yaml, params/shape_control.yaml]
    parameters:
      metric_prefix: ""
  - name: finger_controller
    package: pliant_nodes
    executable: finger_controller
    params_files: [params/shape_object.yaml, params/shape_control.yaml]
ready:
  timeout_s: 30
  topics: [object_boundary, finger_state, clock]
  call: [sim_resume]   # sim time starts once every node is up (the sim starts paused)
end:
  on_complete: [shape_planner]
  timeout_s: 600   # wall; lockstep makes a loaded machine slower, not wrong
progress_metric: rms_error_m
report: shape
expect:   # the run fails (exit 1) unless every one holds
  rms_error_final_rel: {lt: 0.01}   # final RMS shape error below 1 % of the radius
  peak_finger_force_n: {le: 10.0}   # N, within the fingers' force limit
