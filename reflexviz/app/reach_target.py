"""Where *Reach + grasp* sends the fingertip centre on a robot, which cannot see the object: a
marker to drag in the scene and a field to type, kept in step."""

from __future__ import annotations

import numpy as np
import viser


class ReachTarget:
    """Built in the GUI container open where it is made."""

    def __init__(self, server: viser.ViserServer, position: np.ndarray):
        position = tuple(float(v) for v in position)
        self.field = server.gui.add_vector3("Reach target (m)", position, step=0.001,
                                            hint="Where Reach + grasp brings the fingertip centre (drag the red marker)")
        self.marker = server.scene.add_transform_controls("/gizmos/reach_target", scale=0.06, disable_rotations=True,
                                                          position=position)
        server.scene.add_icosphere("/gizmos/reach_target/dot", radius=0.008, color=(220, 53, 69))
        self._syncing = False

        @self.marker.on_update
        def _(_) -> None:
            self._sync(lambda: setattr(self.field, "value", tuple(float(v) for v in self.marker.position)))

        @self.field.on_update
        def _(_) -> None:
            self._sync(lambda: setattr(self.marker, "position", self.value))

    def _sync(self, fn) -> None:
        if not self._syncing:
            self._syncing = True
            try:
                fn()
            finally:
                self._syncing = False

    @property
    def value(self) -> np.ndarray:
        return np.array(self.field.value, dtype=float)
