description: The target_point task with the passivity-based controller (observer + passivity controller per finger)
nodes:
  - name: deformable_sim
    package: pliant_nodes
    executable: deformable_sim
    params_files: [params/deformable_sim.yaml, params/target_object.yaml]
    # Five Python processes, free-running at 1.0x real time (see README, "Real time").
    parameters: {start_paused: true, publish_rate_hz: 100.0}
  - name: target_planner
    package: pliant_nodes
    executable: target_planner
    params_files: [params/target_control.yaml]
  - name: finger_controller
    namespace: finger_0
    package: pliant_nodes
    executable: target_finger_controller
    params_files: [params/target_control.yaml]
    parameters: {finger: 0, target_control: passivity}
    remappings: {fingers/command: /fingers/command, object/target: /object/target, target/desired: /target/desired, target/contacts: /target/contacts}
  - name: finger_controller
    namespace: finger_1
    package: pliant_nodes
    executable: target_finger_controller
    params_files: [params/target_control.yaml]
    parameters: {finger: 1, target_control: passivity}
    remappings: {fingers/command: /fingers/command, object/target: /object/target, target/desired: /target/desired, target/contacts: /target/contacts}
  - name: finger_controller
    namespace: finger_2
    package: pliant_nodes
    executable: target_finger_controller
    params_files: [params/target_control.yaml]
    parameters: {finger: 2, target_control: passivity}
    remappings: {fingers/command: /fingers/command, object/target: /object/target, target/desired: /target/desired, target/contacts: /target/contacts}
ready:
  timeout_s: 60
  topics: [object_boundary, object_target, clock]
  call: [sim_resume]   # sim time starts once every node is up (the sim starts paused)
end:
  on_complete: [target_planner]
  timeout_s: 600   # wall; lockstep makes a loaded machine slower, not wrong
progress_metric: target_error_m
report: target
expect:   # the run fails (exit 1) unless every one holds
  target_error_final_m: {lt: 0.0005}   # within 0.5 mm of the goal, 8 s after the motion starts
  min_observer_energy_j: {ge: -1.0e-9} # every finger's port stays passive
  max_pull_force_n: {le: 0.0}
  peak_finger_force_n: {le: 10.0}
