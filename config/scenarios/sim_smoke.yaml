description: Smoke test of the orchestrator with two probe nodes (stand-in until the simulator lands)
nodes:
  - name: probe_a
    package: pliant_nodes
    executable: pliant_probe
    namespace: a
    parameters: {rate_hz: 20.0, complete_after_s: 2.0}
  - name: probe_b
    package: pliant_nodes
    executable: pliant_probe
    namespace: b
    params_files: [params/pliant_probe.yaml]
ready:
  timeout_s: 30
  topics: [probe_heartbeat]
end:
  on_complete: [probe_a]
  duration_s: 30
progress_metric: probe_beats
expect:   # the run fails (exit 1) unless every one holds
  probe_beats: {gt: 0.0}
