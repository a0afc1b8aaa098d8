description: The simulated deformable disc alone, fingers holding still, 5 s of sim time at 10x real time
nodes:
  - name: deformable_sim
    package: pliant_nodes
    executable: deformable_sim
    params_files: [params/deformable_sim.yaml]
    parameters: {real_time_factor: 10.0}
ready:
  timeout_s: 30
  topics: [object_boundary, finger_state, clock]
end:
  duration_s: 5.0
  clock: sim
progress_metric: sim_elastic_energy_j
expect:   # the run fails (exit 1) unless every one holds
  sim_time_s: {ge: 4.0}                # the simulator ran (metrics once per simulated second)
  sim_commands_rejected: {eq: 0.0}
