"""rps3_msgs_py: the contract of the rps3 ROS 2 graph (see :mod:`rps3_msgs_py.contract`).

``contract``, ``convert`` and ``cdr`` import no rclpy (bag analysis uses them); ``ros`` builds
rclpy QoS profiles and messages from the contract.
"""
