"""tools/ros2_policy_node.py against a stand-in rclpy (ROS 2 is not installed here), so the
example cannot rot: an image message in, the policy's action out as Twist commands."""

import importlib.util
import math
import sys
import types
from pathlib import Path

import cv2
import numpy as np
import torch

from merlin.config import TrainConfig
from merlin.models import build_model
from merlin.policy import Policy

NODE = Path(__file__).resolve().parents[1] / "tools" / "ros2_policy_node.py"


class _Vector:
    x = y = z = 0.0


class Twist:
    def __init__(self):
        self.linear, self.angular = _Vector(), _Vector()


class Image:
    pass


class Node:
    def __init__(self, name):
        self.name, self.published, self.timers, self.subscriptions = name, [], [], []

    def declare_parameter(self, name, default):
        return types.SimpleNamespace(value=default)

    def create_publisher(self, kind, topic, depth):
        return types.SimpleNamespace(publish=self.published.append)

    def create_subscription(self, kind, topic, callback, depth):
        self.subscriptions.append((kind, topic, callback))

    def create_timer(self, seconds, callback):
        self.timers.append((seconds, callback))
        return len(self.timers)

    def destroy_timer(self, timer):
        pass


def _stand_ins(monkeypatch, spun):
    rclpy = types.ModuleType("rclpy")
    rclpy.init, rclpy.shutdown = (lambda args=None: None), (lambda: None)
    rclpy.spin = spun.append
    rclpy.utilities = types.SimpleNamespace(remove_ros_args=lambda args: [a for a in args if a != "--ros-args"])
    modules = {"rclpy": rclpy, "rclpy.utilities": rclpy.utilities, "rclpy.node": types.SimpleNamespace(Node=Node),
               "geometry_msgs": types.ModuleType("geometry_msgs"),
               "geometry_msgs.msg": types.SimpleNamespace(Twist=Twist),
               "sensor_msgs": types.ModuleType("sensor_msgs"), "sensor_msgs.msg": types.SimpleNamespace(Image=Image)}
    for name, module in modules.items():
        monkeypatch.setitem(sys.modules, name, module)


def _load_node_module():
    spec = importlib.util.spec_from_file_location("ros2_policy_node", NODE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_ros2_node_publishes_the_policys_action_then_stops(tmp_path, monkeypatch):
    spun = []
    _stand_ins(monkeypatch, spun)
    config = TrainConfig(data=["a.h5", "b.h5"], image_size=40, feature_dim=32, hidden=16)
    torch.manual_seed(0)
    policy = Policy(build_model(config, 2), config, greedy=True)
    monkeypatch.setattr(Policy, "load", classmethod(lambda cls, run: policy))
    target = np.random.default_rng(0).integers(0, 256, (48, 48, 3), dtype=np.uint8)
    cv2.imwrite(str(tmp_path / "target.png"), cv2.cvtColor(target, cv2.COLOR_RGB2BGR))
    node_module = _load_node_module()
    node_module.main(["ros2_policy_node.py", "RUN", str(tmp_path / "target.png"), "--ros-args"])
    (node,) = spun
    (kind, topic, on_image), = node.subscriptions
    assert kind is Image and topic == "image"
    camera = np.random.default_rng(1).integers(0, 256, (240, 320, 3), dtype=np.uint8)
    message = types.SimpleNamespace(data=camera.tobytes(), height=240, width=320, encoding="rgb8")
    on_image(message)
    on_image(message)  # while moving: ignored
    expected = policy.act(camera, target).action
    (twist,) = node.published
    assert (twist.linear.x, twist.angular.z) == node_module.twist_for(expected, 0.1, 0.5)
    (seconds, stop), = node.timers
    assert seconds == (0.5 / 0.1 if expected in ("forward", "backward") else (math.pi / 2) / 0.5)
    stop()
    assert node.published[-1].linear.x == 0 and node.published[-1].angular.z == 0 and node.moving is None
    bgr = types.SimpleNamespace(data=camera[..., ::-1].tobytes(), height=240, width=320, encoding="bgr8")
    on_image(bgr)  # the same picture in BGR: the same decision
    assert (node.published[-1].linear.x, node.published[-1].angular.z) == node_module.twist_for(expected, 0.1, 0.5)
