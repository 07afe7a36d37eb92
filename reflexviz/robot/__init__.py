"""Robot model, kinematics and collision model (Pinocchio + coal), read from ``scenes/``."""

from reflexviz.robot.collision import CollisionModel, Distances
from reflexviz.robot.model import FingertipKinematics, RobotModel
from reflexviz.robot.scene import SceneError, SceneSpec, default_scene_path, load_scene

__all__ = [
    "CollisionModel",
    "Distances",
    "FingertipKinematics",
    "RobotModel",
    "SceneError",
    "SceneSpec",
    "default_scene_path",
    "load_scene",
]
