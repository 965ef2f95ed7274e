"""Kinematic models of robot arms for reproducing learned motions (see ``registry``)."""

from dsmp.robots.registry import (
    IDEAL,
    Robot,
    RobotInfo,
    describe_robot,
    difference,
    ee_jacobian,
    ee_pose,
    ee_pose_and_jacobian,
    example_robot_data_robots_dir,
    integrate,
    is_named_robot,
    list_robots,
    load_robot,
    random_configuration,
    within_limits,
)

__all__ = [
    "IDEAL",
    "Robot",
    "RobotInfo",
    "describe_robot",
    "difference",
    "ee_jacobian",
    "ee_pose",
    "ee_pose_and_jacobian",
    "example_robot_data_robots_dir",
    "integrate",
    "is_named_robot",
    "list_robots",
    "load_robot",
    "random_configuration",
    "within_limits",
]
