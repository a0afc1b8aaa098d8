description: Circle → ellipse, 36 fingers, one finger_controller node per finger (decentralized control), composed into 4 container processes of 9 nodes
nodes:
  - name: deformable_sim
    package: pliant_nodes
    executable: deformable_sim
    params_files: [params/deformable_sim.yaml, params/shape_object.yaml]
    # Free-running (no lockstep) at 1.0x real time, as hardware runs.
    parameters: {start_paused: true, publish_rate_hz: 100.0}
  - name: shape_planner
    package: pliant_nodes
    executable: shape_planner
    params_files: [params/shape_object.yaml, params/shape_control.yaml]
    parameters: {metric_prefix: ""}
  # One node per finger, each in its own namespace (finger_K) with its own parameters, its
  # topics remapped to the shared ones; nine nodes share each container process (one
  # executor), so 36 controllers cost 4 Python processes, not 36.
  - &finger
    name: finger_controller
    namespace: finger_0
    container: fingers_0
    package: pliant_nodes
    executable: finger_controller
    # The gains for this loop's delay (params/shape_decentralized.yaml says why).
    params_files: [params/shape_object.yaml, params/shape_control.yaml, params/shape_decentralized.yaml]
    parameters: {fingers: [0]}
    remappings: {fingers/state: /fingers/state, fingers/command: /fingers/command, shape/desired_contacts: /shape/desired_contacts}
  - {<<: *finger, namespace: finger_1, container: fingers_0, parameters: {fingers: [1]}}
  - {<<: *finger, namespace: finger_2, container: fingers_0, parameters: {fingers: [2]}}
  - {<<: *finger, namespace: finger_3, container: fingers_0, parameters: {fingers: [3]}}
  - {<<: *finger, namespace: finger_4, container: fingers_0, parameters: {fingers: [4]}}
  - {<<: *finger, namespace: finger_5, container: fingers_0, parameters: {fingers: [5]}}
  - {<<: *finger, namespace: finger_6, container: fingers_0, parameters: {fingers: [6]}}
  - {<<: *finger, namespace: finger_7, container: fingers_0, parameters: {fingers: [7]}}
  - {<<: *finger, namespace: finger_8, container: fingers_0, parameters: {fingers: [8]}}
  - {<<: *finger, namespace: finger_9, container: fingers_1, parameters: {fingers: [9]}}
  - {<<: *finger, namespace: finger_10, container: fingers_1, parameters: {fingers: [10]}}
  - {<<: *finger, namespace: finger_11, container: fingers_1, parameters: {fingers: [11]}}
  - {<<: *finger, namespace: finger_12, container: fingers_1, parameters: {fingers: [12]}}
  - {<<: *finger, namespace: finger_13, container: fingers_1, parameters: {fingers: [13]}}
  - {<<: *finger, namespace: finger_14, container: fingers_1, parameters: {fingers: [14]}}
  - {<<: *finger, namespace: finger_15, container: fingers_1, parameters: {fingers: [15]}}
  - {<<: *finger, namespace: finger_16, container: fingers_1, parameters: {fingers: [16]}}
  - {<<: *finger, namespace: finger_17, container: fingers_1, parameters: {fingers: [17]}}
  - {<<: *finger, namespace: finger_18, container: fingers_2, parameters: {fingers: [18]}}
  - {<<: *finger, namespace: finger_19, container: fingers_2, parameters: {fingers: [19]}}
  - {<<: *finger, namespace: finger_20, container: fingers_2, parameters: {fingers: [20]}}
  - {<<: *finger, namespace: finger_21, container: fingers_2, parameters: {fingers: [21]}}
  - {<<: *finger, namespace: finger_22, container: fingers_2, parameters: {fingers: [22]}}
  - {<<: *finger, namespace: finger_23, container: fingers_2, parameters: {fingers: [23]}}
  - {<<: *finger, namespace: finger_24, container: fingers_2, parameters: {fingers: [24]}}
  - {<<: *finger, namespace: finger_25, container: fingers_2, parameters: {fingers: [25]}}
  - {<<: *finger, namespace: finger_26, container: fingers_2, parameters: {fingers: [26]}}
  - {<<: *finger, namespace: finger_27, container: fingers_3, parameters: {fingers: [27]}}
  - {<<: *finger, namespace: finger_28, container: fingers_3, parameters: {fingers: [28]}}
  - {<<: *finger, namespace: finger_29, container: fingers_3, parameters: {fingers: [29]}}
  - {<<: *finger, namespace: finger_30, container: fingers_3, parameters: {fingers: [30]}}
  - {<<: *finger, namespace: finger_31, container: fingers_3, parameters: {fingers: [31]}}
  - {<<: *finger, namespace: finger_32, container: fingers_3, parameters: {fingers: [32]}}
  - {<<: *finger, namespace: finger_33, container: fingers_3, parameters: {fingers: [33]}}
  - {<<: *finger, namespace: finger_34, container: fingers_3, parameters: {fingers: [34]}}
  - {<<: *finger, namespace: finger_35, container: fingers_3, parameters: {fingers: [35]}}
ready:
  timeout_s: 90
  topics: [object_boundary, finger_state, clock]
  call: [sim_resume]   # sim time starts once every node is up (the sim starts paused)
end:
  on_complete: [shape_planner]
  timeout_s: 600
progress_metric: rms_error_m
report: shape
expect:   # the run fails (exit 1) unless every one holds
  rms_error_final_rel: {lt: 0.01}   # final RMS shape error below 1 % of the radius
  peak_finger_force_n: {le: 10.0}   # N, within the fingers' force limit
