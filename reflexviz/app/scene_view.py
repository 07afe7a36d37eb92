"""The MuJoCo model in viser: one frame per body, its geoms as meshes sent once; each
update moves only the body frames that moved by more than the page shows."""

from __future__ import annotations

import mujoco
import numpy as np
import trimesh
import viser

from reflexviz.app.changes import QUAT_EPS, assign

COLLISION_GROUP = 3


def geom_mesh(model: mujoco.MjModel, g: int, fine: bool = True) -> trimesh.Trimesh | None:
    """The geom's surface in its own frame (every MuJoCo primitive, and meshes); ``fine``: the
    curved primitives with four times the triangles of the coarse ones."""
    t, size = model.geom_type[g], model.geom_size[g]
    T = mujoco.mjtGeom
    if t == T.mjGEOM_BOX:
        return trimesh.creation.box(extents=2 * size)
    if t == T.mjGEOM_SPHERE:
        return trimesh.creation.icosphere(subdivisions=2 if fine else 1, radius=size[0])
    if t == T.mjGEOM_CAPSULE:
        count = [16, 16] if fine else [8, 8]
        return trimesh.creation.capsule(height=2 * size[1], radius=size[0], count=count)
    if t == T.mjGEOM_CYLINDER:
        return trimesh.creation.cylinder(radius=size[0], height=2 * size[1], sections=24 if fine else 12)
    if t == T.mjGEOM_ELLIPSOID:
        mesh = trimesh.creation.icosphere(subdivisions=3 if fine else 2, radius=1.0)
        mesh.apply_scale(size)
        return mesh
    if t == T.mjGEOM_PLANE:
        ext = [2 * size[0] if size[0] > 0 else 4.0, 2 * size[1] if size[1] > 0 else 4.0, 0.002]
        mesh = trimesh.creation.box(extents=ext)
        mesh.apply_translation([0, 0, -0.001])
        return mesh
    if t == T.mjGEOM_MESH:
        mid = model.geom_dataid[g]
        v0, nv = model.mesh_vertadr[mid], model.mesh_vertnum[mid]
        f0, nf = model.mesh_faceadr[mid], model.mesh_facenum[mid]
        return trimesh.Trimesh(model.mesh_vert[v0:v0 + nv].copy(), model.mesh_face[f0:f0 + nf].copy(), process=False)
    if t == T.mjGEOM_HFIELD:
        h = model.geom_dataid[g]
        nrow, ncol = model.hfield_nrow[h], model.hfield_ncol[h]
        sx, sy, sz, base = model.hfield_size[h]
        z = model.hfield_data[model.hfield_adr[h]:model.hfield_adr[h] + nrow * ncol].reshape(nrow, ncol) * sz
        xs, ys = np.meshgrid(np.linspace(-sx, sx, ncol), np.linspace(-sy, sy, nrow))
        vertices = np.column_stack([xs.ravel(), ys.ravel(), z.ravel()])
        k = np.arange(nrow * ncol).reshape(nrow, ncol)
        a, b, c, d = k[:-1, :-1].ravel(), k[:-1, 1:].ravel(), k[1:, :-1].ravel(), k[1:, 1:].ravel()
        faces = np.concatenate([np.column_stack([a, b, d]), np.column_stack([a, d, c])])
        return trimesh.Trimesh(vertices, faces, process=False)
    return None  # SDF geoms (plugins) are not drawn


def _colour(model: mujoco.MjModel, g: int) -> tuple[tuple[int, int, int], float]:
    mat = model.geom_matid[g]
    rgba = model.mat_rgba[mat] if mat >= 0 else model.geom_rgba[g]
    return tuple(int(255 * c) for c in rgba[:3]), float(rgba[3])  # type: ignore[return-value]


class MujocoSceneView:
    """Bodies under ``/world``; geoms of the collision group only when asked (fingertips always)."""

    def __init__(self, server: viser.ViserServer, model: mujoco.MjModel, always_show: set[int] = frozenset(),
                 root: str = "/world", ghost: tuple[int, int, int] | None = None,
                 offset: tuple[float, float, float] = (0.0, 0.0, 0.0), fine: bool = True):
        """``ghost``: draw every visible geom translucent in this colour (a compared run), its
        table fainter, the whole scene shifted by ``offset`` so that it stands beside the main one;
        ``fine``: fine or coarse curved primitives (:func:`geom_mesh`)."""
        self.server, self.model, self.root, self.ghost, self.fine = server, model, root, ghost, fine
        self.root_frame = server.scene.add_frame(root, show_axes=False, position=offset)
        self.bodies: dict[int, viser.FrameHandle] = {}
        self.visual: dict[int, list[tuple[viser.MeshHandle, float]]] = {}  # per body: its drawn geoms, their alpha
        self.collision_handles: list[viser.MeshHandle] = []
        self.build(always_show)

    def build(self, always_show: set[int] = frozenset()) -> None:
        m = self.model
        for b in range(m.nbody):
            geoms = [g for g in range(m.ngeom) if m.geom_bodyid[g] == b]
            if not geoms:
                continue
            name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b) or f"body{b}"
            frame = self.server.scene.add_frame(f"{self.root}/{name}", show_axes=False)
            self.bodies[b] = frame
            for g in geoms:
                mesh = geom_mesh(m, g, self.fine)
                if mesh is None:
                    continue
                colour, alpha = _colour(m, g)
                collision = m.geom_group[g] >= COLLISION_GROUP and g not in always_show
                if collision:
                    colour, alpha = (230, 120, 60), 0.35
                elif self.ghost is not None:
                    colour, alpha = self.ghost, (0.15 if b == 0 else 0.3)
                handle = self.server.scene.add_mesh_simple(
                    f"{self.root}/{name}/geom{g}", mesh.vertices, mesh.faces, color=colour,
                    opacity=alpha if alpha < 1 else None, position=m.geom_pos[g], wxyz=m.geom_quat[g],
                    visible=not collision, flat_shading=False)
                if collision:
                    self.collision_handles.append(handle)
                else:
                    self.visual.setdefault(b, []).append((handle, alpha))

    def show_collision(self, show: bool) -> None:
        for h in self.collision_handles:
            h.visible = show

    def see_through(self, body: int, opacity: float | None) -> None:
        """Draw a body's geoms at ``opacity`` (None: as the model has them)."""
        for handle, alpha in self.visual.get(body, ()):
            value = alpha if opacity is None else min(alpha, opacity)
            handle.opacity = value if value < 1 else None

    def update(self, xpos: np.ndarray, xquat: np.ndarray) -> None:
        """Move the body frames that moved (no geometry is re-sent)."""
        for b, frame in self.bodies.items():
            assign(frame, "position", xpos[b])
            assign(frame, "wxyz", xquat[b], QUAT_EPS)

    def remove(self) -> None:
        for frame in self.bodies.values():
            frame.remove()
        self.root_frame.remove()
        self.bodies.clear()
        self.visual.clear()
        self.collision_handles.clear()
