"""A ROS 2 node that drives a robot with a trained gridnav policy (merlin.policy.Policy).

    python tools/ros2_policy_node.py RUN TARGET.png [--ros-args -p grid_step:=0.5 ...]

It subscribes to ``image`` (sensor_msgs/Image, rgb8 or bgr8), decides one discrete action
per image while the robot stands still, and publishes it on ``cmd_vel``
(geometry_msgs/Twist): forward/backward at ``speed`` m/s for grid_step/speed seconds, turns
at ``turn_rate`` rad/s for a quarter turn, then a zero Twist. rclpy is imported only here.
"""

import math
import sys

import numpy as np


def twist_for(action: str, speed: float, turn_rate: float):
    """(linear x m/s, angular z rad/s) of a discrete action."""
    return {"forward": (speed, 0.0), "backward": (-speed, 0.0), "turn_left": (0.0, turn_rate),
            "turn_right": (0.0, -turn_rate)}[action]


def make_node(policy, target, node_class, image_class, twist_class):
    class PolicyNode(node_class):
        def __init__(self):
            super().__init__("gridnav_policy")
            self.step = self.declare_parameter("grid_step", 0.5).value
            self.speed = self.declare_parameter("speed", 0.1).value
            self.turn_rate = self.declare_parameter("turn_rate", 0.5).value
            self.publisher = self.create_publisher(twist_class, "cmd_vel", 1)
            self.create_subscription(image_class, "image", self.on_image, 1)
            self.moving = None

        def on_image(self, message):
            if self.moving is not None:
                return
            pixels = np.frombuffer(bytes(message.data), np.uint8).reshape(message.height, message.width, 3)
            decision = policy.act(pixels[..., ::-1] if message.encoding == "bgr8" else pixels, target)
            twist = twist_class()
            twist.linear.x, twist.angular.z = twist_for(decision.action, self.speed, self.turn_rate)
            seconds = self.step / self.speed if twist.linear.x else (math.pi / 2) / self.turn_rate
            self.publisher.publish(twist)
            self.moving = self.create_timer(seconds, self.stop)

        def stop(self):
            self.publisher.publish(twist_class())
            self.destroy_timer(self.moving)
            self.moving = None

    return PolicyNode()


def main(argv=None):
    import cv2
    import rclpy
    import rclpy.utilities
    from geometry_msgs.msg import Twist
    from rclpy.node import Node
    from sensor_msgs.msg import Image

    from merlin.policy import Policy

    argv = rclpy.utilities.remove_ros_args(argv or sys.argv)
    run, target_path = argv[1], argv[2]
    target = cv2.imread(target_path)
    if target is None:
        sys.exit(f"{target_path}: cannot read the target image")
    rclpy.init(args=argv)
    rclpy.spin(make_node(Policy.load(run), cv2.cvtColor(target, cv2.COLOR_BGR2RGB), Node, Image, Twist))
    rclpy.shutdown()


if __name__ == "__main__":
    main()
