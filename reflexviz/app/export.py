"""Export a replay as a self-contained static viewer: viser's scene serializer and its static
client in one HTML file that opens from disk or any static web host, with no Python."""

from __future__ import annotations

import math
from pathlib import Path
from string import Template

import viser

from reflexviz._data import static_dir
from reflexviz.app._quiet import quiet_viser
from reflexviz.app.access import free_port
from reflexviz.app.overlays import Overlays
from reflexviz.app.replay import ReplayScene
from reflexviz.app.scene_view import MujocoSceneView
from reflexviz.app.truth_overlay import TruthOverlay
from reflexviz.grasp.stability import mean_angle_label
from reflexviz.recording import Recording
from reflexviz.studies.compare import METHOD_COLOURS

GHOST_SPACING = 1.25  # m along y between the main scene and each ghost scene: a table's width and a gap


def ghost_offset(k: int) -> tuple[float, float, float]:
    """Ghost k stands on its own copy of the table beside the main scene, on the side away from
    the default cameras (+y), one after another."""
    return (0.0, GHOST_SPACING * (k + 1), 0.0)
FPS = 30.0


def add_ghost(server: viser.ViserServer, scene: ReplayScene, k: int) -> MujocoSceneView:
    """Compared run k, translucent in its method's colour, standing beside the main scene, labelled."""
    method = scene.rec.method
    root = f"/ghost{k}_{method}"
    view = MujocoSceneView(server, scene.model, root=root, ghost=METHOD_COLOURS.get(method, (150, 150, 150)),
                           offset=ghost_offset(k))
    server.scene.add_label(f"{root}/label", method, position=(0.5, 0.0, 0.45))
    return view


def summary(rec: Recording) -> str:
    lift = next((i for i, p in enumerate(rec.phase) if p == "lifting"), None)
    sensed, true = (f"{a[lift]:.1f}°" if lift is not None and math.isfinite(a[lift]) else "–"
                    for a in (rec.mean_angle_deg(), rec.true_mean_angle_deg()))
    return (f"{rec.method} · {rec.header['config']['object']} · {rec.duration:.1f} s · "
            f"{mean_angle_label(rec.angles.shape[1])} at lift {sensed} sensed" + (f", {true} true" if rec.has_truth else "") +
            f" · last mode {rec.phase[-1]}")


def export_replay(main: Recording, out: Path, ghosts: tuple[Recording, ...] = (), fps: float = FPS,
                  title: str | None = None) -> Path:
    """Write ``out/index.html``; ``ghosts`` are drawn translucent beside ``main``, in sync."""
    with quiet_viser():
        server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
        try:
            server.scene.set_up_direction("+z")
            server.initial_camera.position = (1.05, -0.55, 0.55)
            server.initial_camera.look_at = (0.5, 0.0, 0.12)
            scene = ReplayScene(main)
            tips = {scene.model.geom(t.geom).id for t in scene.spec.fingertips}
            view = MujocoSceneView(server, scene.model, always_show=tips)
            robot = scene.robot
            overlays = Overlays(server, robot.num_fingers, robot.tip_radii, robot.reference_directions)
            truth = TruthOverlay(server, robot.num_fingers)
            others = []
            for k, g in enumerate(ghosts):
                gs = ReplayScene(g)
                others.append((g, gs, add_ghost(server, gs, k)))
            server.scene.add_label("/world/label", main.method, position=(0.5, 0.0, 0.45))
            if ghosts:
                middle = 0.5 * GHOST_SPACING * len(ghosts)
                server.initial_camera.position = (2.6, middle - 1.6, 1.5)
                server.initial_camera.look_at = (0.45, middle, 0.1)
            params = main.header["params"]  # the log's own threshold and cap (read_log checks they are there)
            threshold, delta = float(params["stable_threshold_deg"]), float(params["delta_deg"])
            serializer = server.get_scene_serializer()
            duration = max([main.duration, *(g.duration for g in ghosts)])
            for k in range(int(duration * fps) + 1):
                t = k / fps
                frame = scene.frame(main.index_at(t))
                view.update(frame.body_xpos, frame.body_xquat)
                overlays.update(frame, threshold, delta)
                truth.update(frame.truth)
                for g, gs, gv in others:
                    gf = gs.frame(g.index_at(t))
                    gv.update(gf.body_xpos, gf.body_xquat)
                serializer.insert_sleep(1.0 / fps)
            html = serializer.as_html()
        finally:
            server.stop()
    banner = Template((static_dir() / "export_banner.html").read_text()).safe_substitute(
        title=title or f"{main.path.name}", summary=summary(main) + "".join(
            f"<br><span style='color:rgb{METHOD_COLOURS.get(g.method, (150, 150, 150))}'>ghost</span> {summary(g)}"
            for g in ghosts))
    i = html.index("<body")
    i = html.index(">", i) + 1
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "index.html"
    path.write_text(html[:i] + banner + html[i:])
    return path
