# Pliant interface contract: every topic and service of the graph.
# Loaded and validated by pliant_core.contract; nodes take names and QoS only from here.
# Names without a leading '/' resolve in the node's namespace. rate_hz 0 = on events.
# After editing, regenerate the README table: scripts/pliant docs
version: 1

nodes:
  orchestrator: "scripts/pliant run: starts the graph, waits for readiness, collects metrics"
  pliant_probe: "diagnostic node: heartbeat publisher used by doctor and the graph tests"

topics:
  - id: run_metrics
    name: /pliant/metrics
    type: diagnostic_msgs/msg/DiagnosticStatus
    qos: {reliability: reliable, durability: transient_local, depth: 100}
    units: "values are decimal numbers; the key's suffix names the SI unit (e.g. rms_error_final_m)"
    frame: ""
    rate_hz: 0
    publishers: ["*"]
    subscribers: [orchestrator]
    description: "Run metrics. status.name = publishing node's full name, values = key/number pairs."

  - id: run_status
    name: /pliant/run_status
    type: diagnostic_msgs/msg/DiagnosticStatus
    qos: {reliability: reliable, durability: transient_local, depth: 10}
    units: "level OK = task complete, ERROR = task failed; message says why"
    frame: ""
    rate_hz: 0
    publishers: ["*"]
    subscribers: [orchestrator]
    description: "Completion signal a scenario can end on."

  - id: probe_heartbeat
    name: probe/heartbeat
    type: std_msgs/msg/Header
    qos: {reliability: reliable, durability: volatile, depth: 10}
    units: "stamp = node clock time; frame_id carries the sequence number"
    frame: ""
    rate_hz: 10
    publishers: [pliant_probe]
    subscribers: [orchestrator]
    description: "Heartbeat of the diagnostic probe node."

services: []
