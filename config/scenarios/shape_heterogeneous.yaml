description: Heterogeneous object (right half 4x stiffer) → ellipse; position-based control vs the proposed PI + robust controller, side by side (Fig. 4.19)
nodes:
  - name: deformable_sim
    namespace: position_based
    package: pliant_nodes
    executable: deformable_sim
    params_files: [params/deformable_sim.yaml, params/shape_object.yaml, params/shape_heterogeneous.yaml]
    parameters: {start_paused: true, publish_rate_hz: 100.0}
    remappings: {/clock: /position_based/clock}
  - name: shape_planner
    namespace: position_based
    package: pliant_nodes
    executable: shape_planner
    params_files: [params/shape_object.yaml, params/shape_heterogeneous.yaml, params/shape_control.yaml]
    parameters: {metric_prefix: position_based.}
    remappings: {/clock: /position_based/clock}
  - name: finger_controller
    namespace: position_based
    package: pliant_nodes
    executable: finger_controller
    params_files: [params/shape_object.yaml, params/shape_heterogeneous.yaml, params/shape_control.yaml]
    parameters: {control_mode: position}
    remappings: {/clock: /position_based/clock}
  - name: deformable_sim
    namespace: proposed
    package: pliant_nodes
    executable: deformable_sim
    params_files: [params/deformable_sim.yaml, params/shape_object.yaml, params/shape_heterogeneous.yaml]
    parameters: {start_paused: true, publish_rate_hz: 100.0}
    remappings: {/clock: /proposed/clock}
  - name: shape_planner
    namespace: proposed
    package: pliant_nodes
    executable: shape_planner
    params_files: [params/shape_object.yaml, params/shape_heterogeneous.yaml, params/shape_control.yaml]
    parameters: {metric_prefix: proposed.}
    remappings: {/clock: /proposed/clock}
  - name: finger_controller
    namespace: proposed
    package: pliant_nodes
    executable: finger_controller
    params_files: [params/shape_object.yaml, params/shape_heterogeneous.yaml, params/shape_control.yaml]
    parameters: {control_mode: robust}
    remappings: {/clock: /proposed/clock}
ready:
  timeout_s: 60
  topics: [object_boundary, finger_state]
  call: [sim_resume]   # sim time starts once every node is up (the sim starts paused)
end:
  on_complete: [position_based.shape_planner, proposed.shape_planner]
  timeout_s: 180
progress_metric: proposed.rms_error_m
report: shape
expect:   # the run fails (exit 1) unless every one holds
  proposed.rms_error_final_rel: {lt: 0.01}        # the proposed controller reaches the shape
  proposed.peak_finger_force_n: {le: 10.0}
  position_based.rms_error_final_rel: {lt: 0.1}   # the baseline ends near it (about 2.6 %), not diverged
