description: Steer a bevel-tip needle (true curvature 1/100 mm) to a target 80 mm deep; tracker σ 0.5 mm with drop-outs, EKF and controller believe a curvature 20 % low
nodes:
  - name: needle_actuator
    package: pliant_nodes
    executable: needle_actuator
    params_files: [params/needle.yaml]
    parameters: {real_time_factor: 1.0}
  - name: magnetic_tracker
    package: pliant_nodes
    executable: magnetic_tracker
    params_files: [params/needle.yaml, params/needle_sim_time.yaml]
  - name: needle_ekf
    package: pliant_nodes
    executable: needle_ekf
    params_files: [params/needle.yaml, params/needle_sim_time.yaml]
  - name: needle_controller
    package: pliant_nodes
    executable: needle_controller
    params_files: [params/needle.yaml, params/needle_sim_time.yaml]
  - name: needle_target
    package: pliant_nodes
    executable: needle_target
    params_files: [params/needle.yaml, params/needle_sim_time.yaml]
  - name: needle_monitor
    package: pliant_nodes
    executable: needle_monitor
    params_files: [params/needle_sim_time.yaml]
ready:
  timeout_s: 60
  topics: [needle_joint_states, clock, needle_target]
end:
  on_complete: [needle_monitor]
  timeout_s: 600   # wall; lockstep makes a loaded machine slower, not wrong
progress_metric: insertion_length_m
report: needle
expect:   # the run fails (exit 1) unless every one holds
  tip_error_m: {lt: 0.001}             # true tip 1 mm or closer to the target at the end
  reached: {eq: 1.0}                   # the tip reached the target's plane
  actuator_commands_refused: {eq: 0}   # no garbage command (NaN, beyond 10x a speed limit) reached the stage
