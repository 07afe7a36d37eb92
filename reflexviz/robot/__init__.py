"""Robot model, kinematics and collision model (Pinocchio + coal), read from ``scenes/``: one
model per scene, shared; one data per user, evaluated at the configuration it is asked for."""

from reflexviz.robot.collision import CollisionData, CollisionModel, Distances
from reflexviz.robot.model import Kinematics, RobotData, RobotModel
from reflexviz.robot.scene import (SceneError, SceneSpec, default_scene_path, find_scene, installed_scenes, load_scene,
                                   scene_hash)

__all__ = [
    "CollisionData",
    "CollisionModel",
    "Distances",
    "Kinematics",
    "RobotData",
    "RobotModel",
    "SceneError",
    "SceneSpec",
    "default_scene_path",
    "find_scene",
    "installed_scenes",
    "load_scene",
    "scene_hash",
]
