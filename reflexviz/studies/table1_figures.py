"""Figures for Table I: descent paths (like Fig. 5) and CFGD's failure cases (like Fig. 6)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from reflexviz.grasp import stability_angles  # noqa: E402
from reflexviz.studies.surfaces import Superquadric, Surface, Torus, random_surfaces  # noqa: E402
from reflexviz.studies.table1 import SHAPES, DescentSettings, descend  # noqa: E402


def _surface_grid(surface: Surface, index: int, res: int = 28) -> tuple[np.ndarray, ...]:
    u, v = np.meshgrid(np.linspace(0, 2 * np.pi, res), np.linspace(-np.pi / 2, np.pi / 2, res))
    if isinstance(surface, Torus):
        big, small = surface.major[index], surface.minor[index]
        ring = big + small * np.cos(2 * v)
        return ring * np.cos(u), ring * np.sin(u), small * np.sin(2 * v)
    assert isinstance(surface, Superquadric)
    dirs = np.stack([np.cos(v) * np.cos(u), np.cos(v) * np.sin(u), np.sin(v)], axis=-1).reshape(1, -1, 3)
    pts = surface.subset(np.array([index])).retract(dirs).reshape(res, res, 3)
    return pts[..., 0], pts[..., 1], pts[..., 2]


def _draw(ax, surface: Surface, index: int, path: np.ndarray | None, c: np.ndarray, title: str) -> None:
    x, y, z = _surface_grid(surface, index)
    ax.plot_wireframe(x, y, z, color="0.75", linewidth=0.3)
    if path is not None:
        for finger, colour in ((0, "tab:blue"), (1, "tab:orange")):
            ax.plot(*path[:, finger].T, color=colour, linewidth=1.5)
    n = -(surface.subset(np.array([index])).project(c[None])[1][0])
    angles = stability_angles(c, n)
    good = np.mean(angles) < np.deg2rad(5)
    ax.plot(*c.T, "k--", linewidth=1)
    ax.quiver(*c.T, *(0.3 * np.linalg.norm(c[1] - c[0]) * n).T, color="tab:green" if good else "k")
    ax.set_title(f"{title}\nφ = {np.rad2deg(angles[0]):.0f}°, {np.rad2deg(angles[1]):.0f}°", fontsize=8)
    ax.set_axis_off()
    ax.set_box_aspect((1, 1, 1))


def paths_figure(path: Path, seed: int = 0, settings: DescentSettings = DescentSettings()) -> Path:
    """One shape of each kind; the same start descended by PGD (top) and CFGD (bottom)."""
    rng = np.random.default_rng(seed)
    fig = plt.figure(figsize=(9, 6))
    for col, shape in enumerate(SHAPES):
        surface = random_surfaces(shape, rng, 1)
        c0 = surface.random_points(rng, 2)
        for row, method in enumerate(("pgd", "cfgd")):
            result = descend(surface, c0, method, settings, keep_paths=True)
            assert result.paths is not None
            ax = fig.add_subplot(2, 3, 3 * row + col + 1, projection="3d")
            _draw(ax, surface, 0, result.paths[:, 0], result.paths[-1, 0], f"{method.upper()} on {shape}")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def failures_figure(path: Path, seed: int = 0, trials: int = 300, settings: DescentSettings = DescentSettings()) -> Path:
    """Final states of CFGD runs that did not converge (φ₁ = φ₂ = π/2 at the trap)."""
    rng = np.random.default_rng(seed)
    cases: list[tuple[Surface, int, np.ndarray, str]] = []
    for shape in SHAPES:
        surface = random_surfaces(shape, rng, trials)
        result = descend(surface, surface.random_points(rng, 2), "cfgd", settings, keep_paths=True)
        assert result.paths is not None
        for i in np.flatnonzero(~result.converged)[:2]:
            cases.append((surface, int(i), result.paths[:, i], shape))
    fig = plt.figure(figsize=(3 * max(len(cases), 1), 3.2))
    if not cases:
        fig.text(0.5, 0.5, f"no CFGD failures in {trials} trials per shape", ha="center")
    for k, (surface, i, p, shape) in enumerate(cases[:6]):
        ax = fig.add_subplot(1, min(len(cases), 6), k + 1, projection="3d")
        _draw(ax, surface, i, p, p[-1], f"CFGD failure on {shape}")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
