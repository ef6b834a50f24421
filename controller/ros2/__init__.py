"""ROS 2 without ROS: the robot's telemetry in rmw_zenoh's wire format and as rosbag2 files.

* :mod:`controller.ros2.cdr` — the CDR encoder (ROS 2's serialisation) of the types below;
* :mod:`controller.ros2.messages` — the Jazzy types we publish, their definitions and RIHS01 hashes;
* :mod:`controller.ros2.graph` — ROS names, rmw_zenoh's data keys, liveliness tokens, QoS and attachments;
* :mod:`controller.ros2.robot` — the URDF, its joint names and the TF chain of its links;
* :mod:`controller.ros2.translate` — telemetry samples → messages (JointState, TF, the JTC state);
* :mod:`controller.ros2.node` — the node the daemon's telemetry thread publishes (pure: the Zenoh
  calls are :mod:`controller.telemetry`'s);
* :mod:`controller.ros2.rosbag2` — rosbag2 directories (``metadata.yaml`` + MCAP, ``ros2msg`` schemas).

Nothing here imports zenoh; the package needs no ROS installation.
"""
