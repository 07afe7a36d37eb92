"""How the page draws the 3D view: shadows, the environment map's light, fine or coarse meshes
(:class:`~reflexviz.config.ViewSettings`), with a checkbox each.

A browser that renders WebGL on its CPU (SwiftShader, llvmpipe) spends most of each frame on
the environment map's image-based light and on the shadow maps: without both, a grasp drew
several times more frames per second there (README, Benchmarks). An ambient light stands in
for the environment's while it is off.
"""

from __future__ import annotations

from collections.abc import Callable

import viser

from reflexviz.config import ViewSettings

AMBIENT = 3.0  # the ambient light's intensity while the environment map is off: the table about as light as with the map
ENVIRONMENT = "city"  # viser's preset of the map its page shows by default


class Rendering:
    """The checkboxes (in the GUI container open when built) and what they set on every page."""

    def __init__(self, server: viser.ViserServer, settings: ViewSettings, remesh: Callable[[], None]):
        self.server = server
        self.ambient = server.scene.add_light_ambient("/lights/ambient", intensity=AMBIENT,
                                                      visible=not settings.environment_light)
        gui = server.gui
        with gui.add_folder("Rendering", expand_by_default=False):
            self.shadows = gui.add_checkbox("Shadows", settings.shadows,
                                            hint="A browser that renders on its CPU draws faster without")
            self.environment = gui.add_checkbox("Environment light", settings.environment_light,
                                                hint="The environment map's light; without it (an ambient light "
                                                     "instead) a CPU-rendered page draws faster")
            self.fine_meshes = gui.add_checkbox("Fine meshes", settings.fine_meshes,
                                                hint="Coarse spheres, capsules and cylinders draw faster")
        self.shadows.on_update(lambda _: self._lights())
        self.environment.on_update(lambda _: self._environment())
        self.fine_meshes.on_update(lambda _: remesh())
        self._lights()
        if not settings.environment_light:  # on: the page's own default map, nothing to send
            self._environment()

    def _lights(self) -> None:
        self.server.scene.configure_default_lights(True, cast_shadow=bool(self.shadows.value))

    def _environment(self) -> None:
        on = bool(self.environment.value)
        self.server.scene.configure_environment_map(ENVIRONMENT if on else None)
        self.ambient.visible = not on
