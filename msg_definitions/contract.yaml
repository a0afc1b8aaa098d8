# Pliant interface contract: every topic and service of the graph.
# Loaded and validated by pliant_core.contract; nodes take names and QoS only from here.
# Names without a leading '/' resolve in the node's namespace. rate_hz 0 = on events.
# After editing, regenerate the README table: scripts/pliant docs
version: 1

nodes:
  orchestrator: "scripts/pliant run: starts the graph, waits for readiness, collects metrics and the devices' status; with --only it also listens to each other host's node on its fastest periodic topic (liveness)"
  pliant_probe: "diagnostic node: heartbeat publisher used by doctor and the graph tests"
  deformable_sim: "mass-spring-damper object and its fingers, simulated; also the simulated finger hardware"
  finger_driver: "a real finger driver (any backend): same finger topics as deformable_sim"
  finger_controller: "finger control (shape control or target manipulation): commands the fingers"
  shape_planner: "desired contact points and shape error from the object state"
  target_planner: "target task: optimal contacts, finger placement, the target reference, task metrics"
  needle_actuator: "needle insertion stage and rotation motor (backend sim: the needle in tissue)"
  magnetic_tracker: "magnetic tracker driver (backend sim: noisy ground truth; ndi: NDI Aurora/Polaris/Vega)"
  needle_ekf: "continuous-discrete EKF of the needle tip"
  needle_controller: "needle steering to the target: insertion and rotation speeds"
  needle_target: "publishes the target (fixed or drifting with the tissue)"
  needle_monitor: "sim only: compares the truth with the estimate and the target; run metrics and trace"
  player: "bag player: publishes recorded bytes with the recorded timing and QoS"
  recorder: "bag recorder: subscribes to every topic"
  foxglove_bridge: "live view: relays every topic to Foxglove clients over the Foxglove WebSocket protocol"
  task_markers: "live view: draws the task (shape, target point or needle) as markers"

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
    subscribers: [orchestrator, needle_monitor]
    description: "Completion signal a scenario can end on."

  - id: run_state
    name: /pliant/run
    type: diagnostic_msgs/msg/DiagnosticStatus
    qos: {reliability: reliable, durability: transient_local, depth: 10}
    units: "level OK / ERROR; message: started | ended: <reason>"
    frame: ""
    rate_hz: 0
    publishers: [orchestrator]
    subscribers: [orchestrator]
    description: "A run's state, one message per orchestrator (name = orchestrator@host:pid, hardware_id = run id): started when its part of the graph is ready, ended with the reason. A host started with --only and without --ends-run ends its part when another host says the run ended."

  - id: doctor_ping
    name: /pliant/doctor/ping
    type: std_msgs/msg/String
    qos: {reliability: reliable, durability: volatile, depth: 100}
    units: "JSON: from (pid), seq"
    frame: ""
    rate_hz: 20
    publishers: [orchestrator]
    subscribers: [orchestrator]
    description: "scripts/pliant doctor --peers: a ping to the other hosts' doctor --answer."

  - id: doctor_pong
    name: /pliant/doctor/pong
    type: std_msgs/msg/String
    qos: {reliability: reliable, durability: volatile, depth: 100}
    units: "JSON: the ping, plus answer (host, addresses, pid)"
    frame: ""
    rate_hz: 20
    publishers: [orchestrator]
    subscribers: [orchestrator]
    description: "scripts/pliant doctor --answer: the ping echoed, with who answered."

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

  - id: clock
    name: /clock
    type: rosgraph_msgs/msg/Clock
    qos: {reliability: reliable, durability: volatile, depth: 10}
    units: "s (simulation time)"
    frame: ""
    rate_hz: 50
    publishers: [deformable_sim, needle_actuator, player]
    subscribers: ["*"]
    description: "Simulation time; nodes with use_sim_time follow it. Published by the simulators (publish_clock) or by the player (clock: true)."

  - id: graph_reannounce
    name: _pliant/reannounce
    type: std_msgs/msg/Empty
    qos: {reliability: reliable, durability: volatile, depth: 1}
    units: "none (no message is ever sent)"
    frame: ""
    rate_hz: 0
    publishers: ["*"]
    subscribers: []
    description: "Never carries data: every node process creates and destroys a publisher here 1, 2 and 4 s into its spin, so that its participant announces its nodes and endpoints again (discovery names publishers from those announcements; one lost under load kept a respawned controller's commands refused for 7 s)."

  - id: object_boundary
    name: object/boundary
    type: geometry_msgs/msg/PolygonStamped
    qos: {reliability: best_effort, durability: volatile, depth: 10}
    units: "m"
    frame: "world (frame_id parameter)"
    rate_hz: 50
    publishers: [deformable_sim]
    subscribers: [shape_planner, target_planner, recorder, task_markers]
    description: "Boundary points of the object, counter-clockwise; point i is where finger contacts are indexed. Like object/nodes, object/target and object/markers, published only while it has a subscriber."

  - id: object_nodes
    name: object/nodes
    type: geometry_msgs/msg/PoseArray
    qos: {reliability: best_effort, durability: volatile, depth: 10}
    units: "m (positions; orientation identity)"
    frame: "world"
    rate_hz: 50
    publishers: [deformable_sim]
    subscribers: [recorder]
    description: "Every mesh point: the boundary first, then the internal points."

  - id: object_target
    name: object/target
    type: geometry_msgs/msg/PointStamped
    qos: {reliability: best_effort, durability: volatile, depth: 10}
    units: "m"
    frame: "world"
    rate_hz: 50
    publishers: [deformable_sim]
    subscribers: [finger_controller, target_planner, recorder, task_markers]
    description: "The internal target point (barycentric in its rest triangle)."

  - id: finger_state
    name: fingers/state
    type: sensor_msgs/msg/JointState
    qos: {reliability: best_effort, durability: volatile, depth: 10}
    units: "joints finger_<k>/x, finger_<k>/y: position m, velocity m/s, effort N (force applied on the object)"
    frame: "world"
    rate_hz: 50
    publishers: [deformable_sim, finger_driver]
    subscribers: [finger_controller, shape_planner, target_planner, recorder, task_markers]
    description: "State of every finger."

  - id: finger_command
    name: fingers/command
    type: sensor_msgs/msg/JointState
    qos: {reliability: reliable, durability: volatile, depth: 100}
    units: "joints finger_<k>/x, finger_<k>/y: position = targets m, or effort = forces N (one of the two)"
    frame: "world"
    rate_hz: 50
    publishers: [finger_controller]
    subscribers: [deformable_sim, finger_driver]
    description: "Commands for any subset of fingers. NaN, unknown fingers, a missing axis or values beyond limits reject the message; fingers keep their last safe command and hold after command_timeout_s."

  - id: object_markers
    name: object/markers
    type: visualization_msgs/msg/MarkerArray
    qos: {reliability: reliable, durability: volatile, depth: 10}
    units: "m"
    frame: "world"
    rate_hz: 10
    publishers: [deformable_sim]
    subscribers: [recorder]
    description: "Outline, springs, fingers and target for RViz and Foxglove."

  - id: viz_markers
    name: viz/markers
    type: visualization_msgs/msg/MarkerArray
    qos: {reliability: reliable, durability: volatile, depth: 5}
    units: "m"
    frame: "world"
    rate_hz: 10
    publishers: [task_markers]
    subscribers: [recorder]
    description: "The task drawn for the live view: shape (outline, desired curve and contacts, fingers, force arrows), target point (target, path, goal, reference, contacts, push directions) or needle (true, measured and estimated tip, paths, target, covariance ellipsoid)."

  - id: viz_task_values
    name: viz/task_values
    type: std_msgs/msg/Float64MultiArray
    qos: {reliability: reliable, durability: volatile, depth: 5}
    units: "m; NEES dimensionless"
    frame: ""
    rate_hz: 10
    publishers: [task_markers]
    subscribers: [recorder]
    description: "Numbers for the live view's plots (layout.dim[0].label names them, comma-separated; NaN = not known yet). Target point: target_to_goal_m, target_to_reference_m. Needle: estimate_to_target_m, truth_to_target_m, estimate_error_m, nees (6-DoF pose NEES against the truth stamped nearest, within 50 ms; simulation only)."

  - id: sim_status
    name: sim/status
    type: diagnostic_msgs/msg/DiagnosticStatus
    qos: {reliability: reliable, durability: volatile, depth: 10}
    units: "sim_time_s s, real_time_factor (since the last status), elastic_energy_j J, kinetic_energy_j J, commands_accepted, commands_rejected, lockstep_waited_s s (wall), command_lag_max_s s (sim time past the oldest command's stamp), loop_latency_p50_s / loop_latency_p99_s / loop_latency_max_s s (wall time from publishing a finger state to receiving the command that answers it, over the last status period; nan without commands)"
    frame: ""
    rate_hz: 1
    publishers: [deformable_sim]
    subscribers: [orchestrator, recorder]
    description: "Simulator health: achieved real-time factor, energies, command counts; message running/paused."

  - id: shape_desired_contacts
    name: shape/desired_contacts
    type: geometry_msgs/msg/PoseArray
    qos: {reliability: reliable, durability: transient_local, depth: 1}
    units: "m (positions; pose k = desired contact point of finger k)"
    frame: "world"
    rate_hz: 10
    publishers: [shape_planner]
    subscribers: [finger_controller, recorder, task_markers]
    description: "Where each finger should bring its contact point (latched: late controllers get it)."

  - id: shape_rms_error
    name: shape/rms_error
    type: std_msgs/msg/Float64
    qos: {reliability: reliable, durability: volatile, depth: 10}
    units: "m"
    frame: ""
    rate_hz: 10
    publishers: [shape_planner]
    subscribers: [recorder]
    description: "RMS over contacts of |p_c − p_d|."

  - id: shape_contact_errors
    name: shape/contact_errors
    type: std_msgs/msg/Float64MultiArray
    qos: {reliability: reliable, durability: volatile, depth: 10}
    units: "m, one per finger (|p_c − p_d|)"
    frame: ""
    rate_hz: 10
    publishers: [shape_planner]
    subscribers: [recorder]
    description: "Per-contact shape error."

  - id: finger_placement
    name: fingers/placement
    type: std_msgs/msg/Int32MultiArray
    qos: {reliability: reliable, durability: transient_local, depth: 1}
    units: "boundary point indices; data[k] = where finger k is placed"
    frame: ""
    rate_hz: 0
    publishers: [target_planner]
    subscribers: [deformable_sim, recorder]
    description: "Place the (pushing) fingers at these boundary points before the task starts (latched). The simulator re-places its fingers there, holding, at the current sim time."

  - id: target_contacts
    name: target/contacts
    type: geometry_msgs/msg/PoseArray
    qos: {reliability: reliable, durability: transient_local, depth: 1}
    units: "m; pose k: position = contact point of finger k, orientation = yaw of its push direction (about z)"
    frame: "world"
    rate_hz: 0
    publishers: [target_planner]
    subscribers: [finger_controller, recorder, task_markers]
    description: "The optimal contacts of the three pushing fingers and their (inward) push directions (latched)."

  - id: target_desired
    name: target/desired
    type: geometry_msgs/msg/PointStamped
    qos: {reliability: reliable, durability: volatile, depth: 10}
    units: "m"
    frame: "world"
    rate_hz: 100
    publishers: [target_planner]
    subscribers: [finger_controller, recorder, task_markers]
    description: "Reference of the target point: a straight line from the start to the goal at a limited speed."

  - id: target_port
    name: target/port
    type: geometry_msgs/msg/Vector3Stamped
    qos: {reliability: reliable, durability: volatile, depth: 100}
    units: "x = observer energy J, y = passivity damping α N·s/m, z = commanded push force N (≥ 0)"
    frame: ""
    rate_hz: 100
    publishers: [finger_controller]
    subscribers: [target_planner, recorder]
    description: "One finger's passivity port, in its controller's namespace (e.g. /finger_0/target/port). Before target/desired arrives the controller publishes it with z = 0 on each measurement: it holds the plan and a measurement (armed); the planner starts the reference once all three are."

  - id: target_law
    name: target/law
    type: geometry_msgs/msg/Vector3Stamped
    qos: {reliability: reliable, durability: volatile, depth: 10}
    units: "x, y = the target PI integral ∫e, m·s; z = 1 when it agrees with the other two fingers', 0 while a restarted controller has not yet taken theirs"
    frame: ""
    rate_hz: 10
    publishers: [finger_controller]
    subscribers: [finger_controller, recorder]
    description: "One finger's share of the law the three must agree on, in its controller's namespace (e.g. /finger_0/target/law), stamped with the measurement it answered: on its first answer, then every peer_timeout_s / 2.5 (0.1 s) of measurement time, however fast the controller answers. Each controller hears the other two: it integrates only while both are heard within peer_timeout_s, pulls its integral to the three's mean, and a restarted one takes theirs before it integrates."

  - id: needle_command
    name: needle/command
    type: sensor_msgs/msg/JointState
    qos: {reliability: reliable, durability: volatile, depth: 10}
    units: "joints insertion (velocity m/s), rotation (velocity rad/s)"
    frame: ""
    rate_hz: 50
    publishers: [needle_controller]
    subscribers: [needle_actuator, recorder]
    description: "Velocity commands. NaN is refused and stops the axes; speeds beyond the limits are clamped (counted); no command for command_timeout_s brings the axes to rest."

  - id: needle_joint_states
    name: needle/joint_states
    type: sensor_msgs/msg/JointState
    qos: {reliability: reliable, durability: volatile, depth: 100}
    units: "joints insertion (position m, velocity m/s), rotation (position rad, velocity rad/s)"
    frame: ""
    rate_hz: 100
    publishers: [needle_actuator]
    subscribers: [needle_ekf, needle_controller, needle_monitor, recorder]
    description: "Measured axis positions and speeds (the EKF's inputs)."

  - id: needle_actuator_status
    name: needle/actuator_status
    type: diagnostic_msgs/msg/DiagnosticStatus
    qos: {reliability: reliable, durability: volatile, depth: 10}
    units: "message = idle / moving / holding / timeout / travel limit / e-stopped; values clamped, rejected"
    frame: ""
    rate_hz: 2
    publishers: [needle_actuator]
    subscribers: [orchestrator, recorder]
    description: "Why the actuator is (not) moving."

  - id: needle_tip_truth
    name: needle/tip_truth
    type: geometry_msgs/msg/PoseStamped
    qos: {reliability: reliable, durability: transient_local, depth: 1000}
    units: "m; orientation = tip frame (z = needle axis)"
    frame: "world"
    rate_hz: 100
    publishers: [needle_actuator]
    subscribers: [magnetic_tracker, needle_monitor, recorder, task_markers]
    description: "Simulation only: the true tip pose. Reliable: needle_monitor judges every estimate against the truth at its stamp (best effort, depth 5, lost samples under load and paired estimates with older truth). Transient local, the last 10 s at 100 Hz: a subscriber matched late (discovery under load once took 2.6 s for one pair of processes while the needle moved) still gets the truth from the start."

  - id: tracker_pose
    name: tracker/pose
    type: geometry_msgs/msg/PoseStamped
    qos: {reliability: reliable, durability: volatile, depth: 100}
    units: "m; stamp = capture time"
    frame: "world"
    rate_hz: 40
    publishers: [magnetic_tracker]
    subscribers: [needle_ekf, needle_monitor, recorder, task_markers]
    description: "Measured tip pose, only when the tool is visible."

  - id: tracker_status
    name: tracker/status
    type: diagnostic_msgs/msg/DiagnosticStatus
    qos: {reliability: reliable, durability: volatile, depth: 100}
    units: "values visible (0/1), quality_m, frame_number (0 unknown), reason (dropout / out_of_volume / driver_error), stamp (capture time, s); level ERROR on a driver error"
    frame: ""
    rate_hz: 40
    publishers: [magnetic_tracker]
    subscribers: [orchestrator, recorder]
    description: "One per sample, visible or not: visibility, quality and frame number."

  - id: needle_estimate
    name: needle/estimate
    type: geometry_msgs/msg/PoseWithCovarianceStamped
    qos: {reliability: reliable, durability: volatile, depth: 100}
    units: "m, covariance m² / rad² (rotation about world x, y, z)"
    frame: "world"
    rate_hz: 40
    publishers: [needle_ekf]
    subscribers: [needle_controller, needle_monitor, recorder, task_markers]
    description: "EKF estimate of the tip pose (stamp = time of the estimate)."

  - id: needle_ekf_state
    name: needle/ekf_state
    type: std_msgs/msg/Float64MultiArray
    qos: {reliability: reliable, durability: volatile, depth: 100}
    units: "data = the estimate's stamp (s), position (x, y, z m), orientation quaternion (x, y, z, w), then the 6 × 6 covariance of the error (position m, rotation about the world axes rad) row by row: 44 numbers"
    frame: ""
    rate_hz: 40
    publishers: [needle_ekf]
    subscribers: [needle_monitor, recorder]
    description: "The full EKF state for diagnostics (NEES)."

  - id: needle_ekf_diagnostics
    name: needle/ekf_diagnostics
    type: diagnostic_msgs/msg/DiagnosticStatus
    qos: {reliability: reliable, durability: volatile, depth: 10}
    units: "values nis, accepted, rejected, inputs_late (poses filtered without their joint states); message tracking / predicting / stale"
    frame: ""
    rate_hz: 2
    publishers: [needle_ekf]
    subscribers: [recorder]
    description: "EKF health: NIS and rejected-measurement counts; WARN when the tracker data is stale."

  - id: needle_target
    name: needle/target
    type: geometry_msgs/msg/PointStamped
    qos: {reliability: reliable, durability: transient_local, depth: 1}
    units: "m"
    frame: "world"
    rate_hz: 10
    publishers: [needle_target]
    subscribers: [needle_controller, needle_monitor, recorder, task_markers]
    description: "Where the needle tip is to go; it may move during insertion (tissue deformation)."

services:
  - id: sim_reset
    name: sim/reset
    type: std_srvs/srv/Trigger
    servers: [deformable_sim]
    clients: []
    description: "Object and fingers back to rest, sim time 0."

  - id: sim_pause
    name: sim/pause
    type: std_srvs/srv/Trigger
    servers: [deformable_sim]
    clients: []
    description: "Stop integrating (topics keep publishing the frozen state)."

  - id: sim_resume
    name: sim/resume
    type: std_srvs/srv/Trigger
    servers: [deformable_sim]
    clients: []
    description: "Integrate again from the paused state."

  - id: needle_estop
    name: needle/estop
    type: std_srvs/srv/Trigger
    servers: [needle_actuator]
    clients: []
    description: "Stop both axes now and refuse commands until needle/reset_estop (latched)."

  - id: needle_reset_estop
    name: needle/reset_estop
    type: std_srvs/srv/Trigger
    servers: [needle_actuator]
    clients: []
    description: "Clear the e-stop; the axes stay at rest until the next command."

  - id: player_pause
    name: player/pause
    type: std_srvs/srv/Trigger
    servers: [player]
    clients: []
    description: "Pause playback (the clock stops too)."

  - id: player_resume
    name: player/resume
    type: std_srvs/srv/Trigger
    servers: [player]
    clients: []
    description: "Resume playback with the recorded timing from where it paused."

  - id: player_step
    name: player/step
    type: std_srvs/srv/Trigger
    servers: [player]
    clients: []
    description: "While paused: publish the next message only."
