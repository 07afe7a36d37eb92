"""reflexviz: run, show and tune a tactile-reactive grasp-adjustment controller.

The Python API, for scripts and notebooks::

    from reflexviz import EpisodeConfig, run_episode
    result = run_episode(EpisodeConfig(object="box:0.05x0.07x0.10", yaw_deg=20))
    result.outcome, result.true_angle_at_lift_deg, result.trajectory.q

Each name is imported when first used, so that ``import reflexviz`` stays light (no MuJoCo,
numba or viser until a name that needs them is asked for) and the layers stay apart.
"""

from __future__ import annotations

from importlib import import_module
from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"

_EXPORTS = {  # name: the module that defines it
    "ControllerParams": "reflexviz.config",
    "SensorParams": "reflexviz.config",
    "load_scene": "reflexviz.robot.scene",
    "Recording": "reflexviz.recording",
    "Session": "reflexviz.runtime.session",
    "EpisodeConfig": "reflexviz.studies.episode",
    "EpisodeResult": "reflexviz.studies.episode",
    "run_episode": "reflexviz.studies.episode",
    "App": "reflexviz.app.app",
}
__all__ = ["__version__", *_EXPORTS]

if TYPE_CHECKING:
    from reflexviz.app.app import App
    from reflexviz.config import ControllerParams, SensorParams
    from reflexviz.recording import Recording
    from reflexviz.robot.scene import load_scene
    from reflexviz.runtime.session import Session
    from reflexviz.studies.episode import EpisodeConfig, EpisodeResult, run_episode


def __getattr__(name: str) -> Any:
    if name not in _EXPORTS:
        raise AttributeError(f"module 'reflexviz' has no attribute {name!r}")
    value = getattr(import_module(_EXPORTS[name]), name)
    globals()[name] = value  # once imported, found directly
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_EXPORTS})
