"""Where *Reach + grasp* sends the fingertip centre on a robot, which cannot see the object: a
labelled marker to drag in the scene and a field to type, kept in step. A place the session
refuses (below the table top, out of the arm's reach, not finite) is refused where it is
made, with a toast naming the limit, and the marker and the field go back to the last
accepted target: what *Reach + grasp* sends is always what the page shows."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import viser

from reflexviz.app.feedback import Feedback

LABEL = "reach target"
COLOUR = (220, 53, 69)


class ReachTarget:
    """Built in the GUI container open where it is made, at ``position`` (the scene's object
    place: a scene placing it out of reach has *Reach + grasp* refused until the marker is moved).
    ``check`` returns a target it accepts as 3 floats and raises ValueError, naming the limit,
    for one it refuses."""

    def __init__(self, server: viser.ViserServer, position: np.ndarray, check: Callable[[np.ndarray], np.ndarray],
                 feedback: Feedback):
        self.check, self.feedback = check, feedback
        self._accepted = np.array(position, dtype=float)
        shown = self._shown(self._accepted)
        self.field = server.gui.add_vector3("Reach target (m)", shown, step=0.001,
                                            hint="Where Reach + grasp brings the fingertip centre (drag the red "
                                                 "'reach target' marker); it starts at the scene's object place")
        self.marker = server.scene.add_transform_controls("/gizmos/reach_target", scale=0.06, disable_rotations=True,
                                                          position=shown)
        server.scene.add_icosphere("/gizmos/reach_target/dot", radius=0.008, color=COLOUR)
        self.label = server.scene.add_label("/gizmos/reach_target/label", LABEL, position=(0.0, 0.0, 0.014),
                                            anchor="bottom-center")
        self._syncing = False

        @self.marker.on_update
        def _(event) -> None:
            if event.phase == "end":  # a drag ends where it was refused: back to the last accepted place
                self._take(np.array(self.marker.position, dtype=float), event.client, "marker")
            elif not self._syncing:
                self._take(np.array(self.marker.position, dtype=float), None, "marker", quiet=True)

        @self.field.on_update
        def _(event) -> None:
            if not self._syncing:
                self._take(np.array(self.field.value, dtype=float), event.client, "field")

    @staticmethod
    def _shown(target: np.ndarray) -> tuple[float, float, float]:
        return tuple(float(v) for v in target)

    def _take(self, target: np.ndarray, client: viser.ClientHandle | None, source: str, quiet: bool = False) -> bool:
        """Accept ``target`` and show it on the other control, or refuse it (a toast, unless
        ``quiet``: the middle of a drag, which is judged again where it ends) and put the
        control it came from back."""
        try:
            self._accepted = self.check(target)
        except ValueError as e:
            if not quiet:
                self.feedback.refused(str(e), client)
                self._sync(lambda: self._put(source, self._accepted))
            return False
        self._sync(lambda: self._put("field" if source == "marker" else "marker", self._accepted))
        return True

    def _put(self, control: str, target: np.ndarray) -> None:
        if control == "marker":
            self.marker.position = self._shown(target)
        else:
            self.field.value = self._shown(target)

    def _sync(self, fn) -> None:
        if not self._syncing:
            self._syncing = True
            try:
                fn()
            finally:
                self._syncing = False

    @property
    def value(self) -> np.ndarray:
        """The last accepted target."""
        return self._accepted.copy()
