# Machine-readable topic contract of the pmech cell (names relative to the cell's
# namespace). Generated from pmech_ros/interfaces/contract.py; tests/test_cell.py checks this file
# and the running nodes' real publishers and subscriptions against it. Every recorded topic
# (all but recorded: false) is also subscribed by recorder_node, keep all, at the topic's
# reliability and durability. drive_driver: what a drive driver in plant_node's place does.
qos_profiles:
  loop:
    reliability: reliable (publishers; loop subscribers in lockstep); best_effort (loop subscribers in realtime)
    history: keep_last
    depth: 1000 (publishers); 100 (loop subscribers); 1 (realtime, a drive driver's cell - the loop process's joint_states, the driver's drive_command)
    durability: transient_local (publishers); volatile (loop subscribers)
  view:
    reliability: reliable
    history: keep_last
    depth: 10
    durability: volatile
  job:
    reliability: reliable
    history: keep_last
    depth: 5
    durability: transient_local
topics:
  joint_states:
    type: sensor_msgs/msg/JointState
    qos: loop
    publishers:
    - plant_node
    subscribers:
    - trajectory_node
    - controller_node
    drive_driver: publishes (reliable, transient local, keep last 1000); the cell's loop process takes
      it best effort, newest only
  reference_horizon:
    type: trajectory_msgs/msg/JointTrajectory
    qos: loop
    publishers:
    - trajectory_node
    subscribers:
    - controller_node
  reference:
    type: sensor_msgs/msg/JointState
    qos: loop
    publishers: []
    subscribers:
    - controller_node
  torque_request:
    type: sensor_msgs/msg/JointState
    qos: loop
    publishers:
    - controller_node
    subscribers:
    - supervisor_node
  drive_command:
    type: sensor_msgs/msg/JointState
    qos: loop
    publishers:
    - supervisor_node
    subscribers:
    - plant_node
    drive_driver: 'subscribes best effort, keep last 1 (the newest command: a late one is held, an old
      one never applied)'
  supervisor/state:
    type: diagnostic_msgs/msg/DiagnosticArray
    qos: loop
    publishers:
    - supervisor_node
    subscribers: []
  output_point:
    type: geometry_msgs/msg/PointStamped
    qos: loop
    publishers:
    - plant_node
    subscribers: []
    sim_only: true
  laser:
    type: sensor_msgs/msg/JointState
    qos: loop
    publishers:
    - supervisor_node
    subscribers: []
  markers:
    type: visualization_msgs/msg/MarkerArray
    qos: view
    publishers:
    - plant_node
    subscribers: []
  clock:
    type: rosgraph_msgs/msg/Clock
    qos: loop
    publishers:
    - plant_node
    subscribers: []
    root_name: /clock
    sim_only: true
  path:
    type: std_msgs/msg/String
    qos: job
    publishers: []
    subscribers:
    - trajectory_node
  path_status:
    type: std_msgs/msg/String
    qos: job
    publishers:
    - trajectory_node
    subscribers: []
  rearm:
    type: std_msgs/msg/Empty
    qos: job
    publishers: []
    subscribers:
    - supervisor_node
    - plant_node
    drive_driver: subscribes (job QoS), as plant_node
  recorder/ready:
    type: std_msgs/msg/Bool
    qos: job
    publishers:
    - recorder_node
    subscribers:
    - plant_node
    recorded: false
  recorder/progress:
    type: std_msgs/msg/Int64
    qos: view
    publishers:
    - recorder_node
    subscribers:
    - plant_node
    recorded: false
  supervisor_node/transition_event:
    type: lifecycle_msgs/msg/TransitionEvent
    qos: view
    publishers:
    - supervisor_node
    subscribers: []
  plant_node/transition_event:
    type: lifecycle_msgs/msg/TransitionEvent
    qos: view
    publishers:
    - plant_node
    subscribers: []
  stops:
    type: diagnostic_msgs/msg/DiagnosticArray
    qos: job
    publishers:
    - controller_node
    - supervisor_node
    - plant_node
    subscribers: []
    drive_driver: publishes its drives' own quick stop the same way (optional; the cell's summary then
      names it)
  /diagnostics:
    type: diagnostic_msgs/msg/DiagnosticArray
    qos: view
    publishers:
    - trajectory_node
    - controller_node
    - supervisor_node
    - plant_node
    subscribers: []
