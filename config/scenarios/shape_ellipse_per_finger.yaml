description: Circle → ellipse with 6 fingers, one finger_controller process per finger, each in its own namespace
nodes:
  - name: deformable_sim
    package: pliant_nodes
    executable: deformable_sim
    params_files: [params/deformable_sim.yaml, params/shape_object.yaml]
    # Eight Python processes share the machine. Lockstep within 0.02 s of every finger's
    # command (a delay of 0.03 s already makes these loops ring) at 0.3x real time: states
    # every 0.003 s of sim time. On 2 cores this runs at about 0.1x real time.
    parameters: {start_paused: true, publish_rate_hz: 100.0, n_fingers: 6, real_time_factor: 0.3, lockstep_max_lag_s: 0.02}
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
