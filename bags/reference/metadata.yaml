rosbag2_bagfile_information:
  version: 9
  storage_identifier: mcap
  duration:
    nanoseconds: 5999000001
  starting_time:
    nanoseconds_since_epoch: 0
  message_count: 36019
  topics_with_message_count:
  - topic_metadata:
      name: /relative_displacement
      type: sensor_msgs/msg/JointState
      serialization_format: cdr
      offered_qos_profiles: "- history: keep_last\n  depth: 100\n  reliability: reliable\n\
        \  durability: volatile\n  deadline:\n    sec: 0\n    nsec: 0\n  lifespan:\n\
        \    sec: 0\n    nsec: 0\n  liveliness: automatic\n  liveliness_lease_duration:\n\
        \    sec: 0\n    nsec: 0\n  avoid_ros_namespace_conventions: false"
      type_description_hash: ''
    message_count: 6000
  - topic_metadata:
      name: /relative_velocity
      type: sensor_msgs/msg/JointState
      serialization_format: cdr
      offered_qos_profiles: "- history: keep_last\n  depth: 100\n  reliability: reliable\n\
        \  durability: volatile\n  deadline:\n    sec: 0\n    nsec: 0\n  lifespan:\n\
        \    sec: 0\n    nsec: 0\n  liveliness: automatic\n  liveliness_lease_duration:\n\
        \    sec: 0\n    nsec: 0\n  avoid_ros_namespace_conventions: false"
      type_description_hash: ''
    message_count: 6000
  - topic_metadata:
      name: /actuator_force
      type: geometry_msgs/msg/WrenchStamped
      serialization_format: cdr
      offered_qos_profiles: "- history: keep_last\n  depth: 100\n  reliability: reliable\n\
        \  durability: volatile\n  deadline:\n    sec: 0\n    nsec: 0\n  lifespan:\n\
        \    sec: 0\n    nsec: 0\n  liveliness: automatic\n  liveliness_lease_duration:\n\
        \    sec: 0\n    nsec: 0\n  avoid_ros_namespace_conventions: false"
      type_description_hash: ''
    message_count: 6001
  - topic_metadata:
      name: /ground_truth
      type: sensor_msgs/msg/JointState
      serialization_format: cdr
      offered_qos_profiles: "- history: keep_last\n  depth: 100\n  reliability: reliable\n\
        \  durability: volatile\n  deadline:\n    sec: 0\n    nsec: 0\n  lifespan:\n\
        \    sec: 0\n    nsec: 0\n  liveliness: automatic\n  liveliness_lease_duration:\n\
        \    sec: 0\n    nsec: 0\n  avoid_ros_namespace_conventions: false"
      type_description_hash: ''
    message_count: 6000
  - topic_metadata:
      name: /disturbance_force
      type: geometry_msgs/msg/WrenchStamped
      serialization_format: cdr
      offered_qos_profiles: "- history: keep_last\n  depth: 100\n  reliability: reliable\n\
        \  durability: volatile\n  deadline:\n    sec: 0\n    nsec: 0\n  lifespan:\n\
        \    sec: 0\n    nsec: 0\n  liveliness: automatic\n  liveliness_lease_duration:\n\
        \    sec: 0\n    nsec: 0\n  avoid_ros_namespace_conventions: false"
      type_description_hash: ''
    message_count: 6000
  - topic_metadata:
      name: /clock
      type: rosgraph_msgs/msg/Clock
      serialization_format: cdr
      offered_qos_profiles: "- history: keep_last\n  depth: 100\n  reliability: reliable\n\
        \  durability: volatile\n  deadline:\n    sec: 0\n    nsec: 0\n  lifespan:\n\
        \    sec: 0\n    nsec: 0\n  liveliness: automatic\n  liveliness_lease_duration:\n\
        \    sec: 0\n    nsec: 0\n  avoid_ros_namespace_conventions: false"
      type_description_hash: ''
    message_count: 6000
  - topic_metadata:
      name: /design
      type: std_msgs/msg/String
      serialization_format: cdr
      offered_qos_profiles: "- history: keep_last\n  depth: 1\n  reliability: reliable\n\
        \  durability: transient_local\n  deadline:\n    sec: 0\n    nsec: 0\n  lifespan:\n\
        \    sec: 0\n    nsec: 0\n  liveliness: automatic\n  liveliness_lease_duration:\n\
        \    sec: 0\n    nsec: 0\n  avoid_ros_namespace_conventions: false"
      type_description_hash: ''
    message_count: 1
  - topic_metadata:
      name: /diagnostics
      type: diagnostic_msgs/msg/DiagnosticArray
      serialization_format: cdr
      offered_qos_profiles: "- history: keep_last\n  depth: 100\n  reliability: reliable\n\
        \  durability: volatile\n  deadline:\n    sec: 0\n    nsec: 0\n  lifespan:\n\
        \    sec: 0\n    nsec: 0\n  liveliness: automatic\n  liveliness_lease_duration:\n\
        \    sec: 0\n    nsec: 0\n  avoid_ros_namespace_conventions: false"
      type_description_hash: ''
    message_count: 17
  compression_format: ''
  compression_mode: ''
  relative_file_paths:
  - reference_0.mcap
  files:
  - path: reference_0.mcap
    starting_time:
      nanoseconds_since_epoch: 0
    duration:
      nanoseconds: 5999000001
    message_count: 36019
  custom_data: null
  ros_distro: jazzy
