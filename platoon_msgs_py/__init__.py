"""Python side of the ``platoon_msgs`` ROS 2 interfaces.

- :mod:`platoon_msgs_py.channels`: the channel table, one row per topic (topic or per-vehicle
  pattern, message type, QoS, and the converter of the message's field specification).
- :mod:`platoon_msgs_py.fields`: field kinds and the generic converter (core dataclasses of
  :mod:`platoon.types` <-> ROS messages, with validation) they drive.
- :mod:`platoon_msgs_py.qos`: the QoS profiles as data, as rclpy profiles, and the rosbag2
  ``offered_qos_profiles`` YAML.
- :mod:`platoon_msgs_py.convert`: :class:`~platoon_msgs_py.convert.InvalidMessageError`, the
  value checks, sim seconds <-> ``builtin_interfaces/Time``.
- :mod:`platoon_msgs_py.topics`: vehicle namespaces ``/vehicle_<id>``.
- :mod:`platoon_msgs_py.decode`: ROS-free decoding and encoding of CDR bytes with rosbags, and
  the ``.msg`` texts for ``ros2msg`` schemas.

Importing any of these imports none of rclpy, the generated ``platoon_msgs`` or (but
``decode``) rosbags; each loads what it needs on first use.
"""

MSG_PACKAGE = "platoon_msgs"
"""Name of the ROS interface package (``ros_ws/src/platoon_msgs``)."""

ROAD_FRAME = "road"
"""``header.frame_id`` of every platoon message: positions along the lane from the road's start."""

__all__ = ["MSG_PACKAGE", "ROAD_FRAME"]
