rosbag2_bagfile_information:
  version: 9
  storage_identifier: mcap
  relative_file_paths:
  - bag_0.mcap
  duration:
    nanoseconds: 3925491794
  starting_time:
    nanoseconds_since_epoch: 1797272897245647733
  message_count: 16181
  topics_with_message_count:
  - topic_metadata:
      name: /recorder/ready
      type: std_msgs/msg/Bool
      serialization_format: cdr
      offered_qos_profiles:
      - history: unknown
        depth: 0
        reliability: reliable
        durability: transient_local
        deadline: &id001
          sec: 9223372036
          nsec: 854775807
        lifespan: *id001
        liveliness: automatic
        liveliness_lease_duration: *id001
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_feb91e995ff9ebd09c0cb3d2aed18b11077585839fb5db80193b62d74528f6c9
    message_count: 1
  - topic_metadata:
      name: /joint_states
      type: sensor_msgs/msg/JointState
      serialization_format: cdr
      offered_qos_profiles:
      - history: unknown
        depth: 0
        reliability: reliable
        durability: transient_local
        deadline: *id001
        lifespan: *id001
        liveliness: automatic
        liveliness_lease_duration: *id001
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e
    message_count: 3143
  - topic_metadata:
      name: /output_point
      type: geometry_msgs/msg/PointStamped
      serialization_format: cdr
      offered_qos_profiles:
      - history: unknown
        depth: 0
        reliability: reliable
        durability: transient_local
        deadline: *id001
        lifespan: *id001
        liveliness: automatic
        liveliness_lease_duration: *id001
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_4c0296af86e01e562e9e0405d138a01537247580076c58ea38d7923ac1045897
    message_count: 3143
  - topic_metadata:
      name: /reference
      type: sensor_msgs/msg/JointState
      serialization_format: cdr
      offered_qos_profiles:
      - history: unknown
        depth: 0
        reliability: reliable
        durability: transient_local
        deadline: *id001
        lifespan: *id001
        liveliness: automatic
        liveliness_lease_duration: *id001
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e
    message_count: 3144
  - topic_metadata:
      name: /clock
      type: rosgraph_msgs/msg/Clock
      serialization_format: cdr
      offered_qos_profiles:
      - history: unknown
        depth: 0
        reliability: reliable
        durability: transient_local
        deadline: *id001
        lifespan: *id001
        liveliness: automatic
        liveliness_lease_duration: *id001
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_692f7a66e93a3c83e71765d033b60349ba68023a8c689a79e48078bcb5c58564
    message_count: 315
  - topic_metadata:
      name: /torque_request
      type: sensor_msgs/msg/JointState
      serialization_format: cdr
      offered_qos_profiles:
      - history: unknown
        depth: 0
        reliability: reliable
        durability: transient_local
        deadline: *id001
        lifespan: *id001
        liveliness: automatic
        liveliness_lease_duration: *id001
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e
    message_count: 3143
  - topic_metadata:
      name: /markers
      type: visualization_msgs/msg/MarkerArray
      serialization_format: cdr
      offered_qos_profiles:
      - history: unknown
        depth: 0
        reliability: reliable
        durability: volatile
        deadline: *id001
        lifespan: *id001
        liveliness: automatic
        liveliness_lease_duration: *id001
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_86cb8800b6fb05b5eff1abd7a56f62a5641d3ae9a1c29e78e67e704f1d067dcf
    message_count: 96
  - topic_metadata:
      name: /drive_command
      type: sensor_msgs/msg/JointState
      serialization_format: cdr
      offered_qos_profiles:
      - history: unknown
        depth: 0
        reliability: reliable
        durability: transient_local
        deadline: *id001
        lifespan: *id001
        liveliness: automatic
        liveliness_lease_duration: *id001
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e
    message_count: 3143
  - topic_metadata:
      name: /supervisor/state
      type: diagnostic_msgs/msg/DiagnosticArray
      serialization_format: cdr
      offered_qos_profiles:
      - history: unknown
        depth: 0
        reliability: reliable
        durability: transient_local
        deadline: *id001
        lifespan: *id001
        liveliness: automatic
        liveliness_lease_duration: *id001
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_5a8a36efb05fb25070fa0fb3810290c0e6cd4862b54a8fb975a1ee8dc55a333e
    message_count: 22
  - topic_metadata:
      name: /diagnostics
      type: diagnostic_msgs/msg/DiagnosticArray
      serialization_format: cdr
      offered_qos_profiles:
      - history: unknown
        depth: 0
        reliability: reliable
        durability: volatile
        deadline: *id001
        lifespan: *id001
        liveliness: automatic
        liveliness_lease_duration: *id001
        avoid_ros_namespace_conventions: false
      - history: unknown
        depth: 0
        reliability: reliable
        durability: volatile
        deadline: *id001
        lifespan: *id001
        liveliness: automatic
        liveliness_lease_duration: *id001
        avoid_ros_namespace_conventions: false
      - history: unknown
        depth: 0
        reliability: reliable
        durability: volatile
        deadline: *id001
        lifespan: *id001
        liveliness: automatic
        liveliness_lease_duration: *id001
        avoid_ros_namespace_conventions: false
      - history: unknown
        depth: 0
        reliability: reliable
        durability: volatile
        deadline: *id001
        lifespan: *id001
        liveliness: automatic
        liveliness_lease_duration: *id001
        avoid_ros_namespace_conventions: false
      - history: unknown
        depth: 0
        reliability: reliable
        durability: volatile
        deadline: *id001
        lifespan: *id001
        liveliness: automatic
        liveliness_lease_duration: *id001
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_5a8a36efb05fb25070fa0fb3810290c0e6cd4862b54a8fb975a1ee8dc55a333e
    message_count: 31
  compression_format: ''
  compression_mode: ''
  files:
  - path: bag_0.mcap
    starting_time:
      nanoseconds_since_epoch: 1797272897245647733
    duration:
      nanoseconds: 3925491794
    message_count: 16181
  custom_data:
    pmech_params: '{"geometry.base_left": [-0.4, 0.0], "geometry.base_right": [0.4,
      0.0], "geometry.l1_left": 0.5, "geometry.l2_left": 0.5, "geometry.l1_right":
      0.5, "geometry.l2_right": 0.5, "geometry.q_offset": [0.0, 0.0], "geometry.laser_mirror":
      [0.0, -0.3], "dynamics.mass": 7.0, "dynamics.rotor_inertia": [0.01, 0.01], "dynamics.gravity":
      [0.0, 0.0], "dynamics.viscous_friction": [0.0, 0.0], "control.working_mode":
      "out-out", "control.main_law": "joint", "control.zeta": 0.7071067811865476,
      "control.settling_time_s": 0.05, "supervisor.strategy": "handover", "supervisor.torque_limit_nm":
      60.0, "supervisor.aux_torque_limit_nm": 20.0, "supervisor.handover_torque_nm":
      30.0, "supervisor.return_torque_nm": 15.0, "supervisor.min_dwell_s": 0.02, "supervisor.ramp_s":
      0.005, "supervisor.max_switch_step_nm": 10.0, "supervisor.aux_min_sigma": 0.05,
      "supervisor.main_min_sigma": 0.2, "supervisor.redundant_weights": [1.0, 1.0],
      "supervisor.watchdog_s": 0.01, "trajectory.kind": "sine", "trajectory.center":
      [0.0, 0.0], "trajectory.amplitude": [0.0, 0.7], "trajectory.omega": 1.0, "trajectory.path":
      "", "trajectory.feed_rate": 0.1, "trajectory.retime": false, "simulation.rate_hz":
      1000.0, "simulation.duration_s": 3.141592653589793, "simulation.substeps": 1,
      "simulation.initial_offset": [0.0, 0.0], "simulation.timing": "lockstep"}'
  ros_distro: jazzy
