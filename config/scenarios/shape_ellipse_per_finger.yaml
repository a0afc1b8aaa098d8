description: Circle → ellipse with 6 fingers, one finger_controller process per finger, each in its own namespace
nodes:
  - name: deformable_sim
    package: pliant_nodes
    executable: deformable_sim
    params_files: [params/deformable_sim.yaml, params/shape_object.yaml]
    # Eight Python processes share the machine, free-running at 1.0x real time: states every
    # 0.01 s; a loop delay of 0.03 s already makes these loops ring (README, "Real time").
    parameters: {start_paused: true, publish_rate_hz: 100.0, n_fingers: 6}
  - name: shape_planner
    package: pliant_nodes
    executable: shape_planner
    params_files: [params/shape_object.yaml, params/shape_control.yaml]
    parameters: {n_fingers: 6, metric_prefix: ""}
  - name: finger_controller
    namespace: finger_0
    package: pliant_nodes
    executable: finger_controller
    params_files: [params/shape_object.yaml, params/shape_control.yaml]
    parameters: {n_fingers: 6, fingers: [0]}
    remappings: {fingers/state: /fingers/state, fingers/command: /fingers/command, shape/desired_contacts: /shape/desired_contacts}
  - name: finger_controller
    namespace: finger_1
    package: pliant_nodes
    executable: finger_controller
    params_files: [params/shape_object.yaml, params/shape_control.yaml]
    parameters: {n_fingers: 6, fingers: [1]}
    remappings: {fingers/state: /fingers/state, fingers/command: /fingers/command, shape/desired_contacts: /shape/desired_contacts}
  - name: finger_controller
    namespace: finger_2
    package: pliant_nodes
    executable: finger_controller
    params_files: [params/shape_object.yaml, params/shape_control.yaml]
    parameters: {n_fingers: 6, fingers: [2]}
    remappings: {fingers/state: /fingers/state, fingers/command: /fingers/command, shape/desired_contacts: /shape/desired_contacts}
  - name: finger_controller
    namespace: finger_3
    package: pliant_nodes
    executable: finger_controller
    params_files: [params/shape_object.yaml, params/shape_control.yaml]
    parameters: {n_fingers: 6, fingers: [3]}
    remappings: {fingers/state: /fingers/state, fingers/command: /fingers/command, shape/desired_contacts: /shape/desired_contacts}
  - name: finger_controller
    namespace: finger_4
    package: pliant_nodes
    executable: finger_controller
    params_files: [params/shape_object.yaml, params/shape_control.yaml]
    parameters: {n_fingers: 6, fingers: [4]}
    remappings: {fingers/state: /fingers/state, fingers/command: /fingers/command, shape/desired_contacts: /shape/desired_contacts}
  - name: finger_controller
    namespace: finger_5
    package: pliant_nodes
    executable: finger_controller
    params_files: [params/shape_object.yaml, params/shape_control.yaml]
    parameters: {n_fingers: 6, fingers: [5]}
    remappings: {fingers/state: /fingers/state, fingers/command: /fingers/command, shape/desired_contacts: /shape/desired_contacts}
ready:
  timeout_s: 60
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
