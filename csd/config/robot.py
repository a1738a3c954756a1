"""The config fields that belong to the robot, and the one step that fills them with the robot's own values."""

from __future__ import annotations

from collections.abc import Collection
from typing import Any

from csd.config.schema import TrainConfig
from csd.config.serial import preset
from robots import Robot, get_robot


def robot_values(robot: Robot) -> dict[str, Any]:
    """The robot-owned fields of a :class:`TrainConfig` (dotted paths) and ``robot``'s value of each."""
    return {
        "env.control.kp": robot.uniform("kp"),
        "env.control.kd": robot.uniform("kd"),
        "env.control.armature": robot.uniform("armature"),
        "env.control.action_scale": robot.action_scale,
        "env.spawn_height": robot.spawn_height,
        "env.base_height_target": robot.base_height_target,
    }


def with_robot_defaults(cfg: TrainConfig, given: Collection[str], robot: Robot | None = None) -> TrainConfig:
    """``cfg`` with the robot's own value (:func:`robot_values`) in every robot-owned field not in ``given``
    (dotted paths); ``robot`` defaults to the one ``cfg.env.scene.robot`` names. Pure: nothing else is read."""
    robot = robot or get_robot(cfg.env.scene.robot)
    return preset(cfg, robot_values(robot), given)[0]
