"""Table I of the paper: convergence of PGD and CFGD to an antipodal grasp on random shapes.

Both contacts start at random surface points, move along the method's tangent
velocity field and are projected back onto the surface (closest point) after every
step, until the mean angle ½(φ₁ + φ₂) falls below the threshold or the iteration
cap is reached. The fingertip normals n_i are the inward surface normals (a
fingertip's outward normal at a contact points into the object).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from reflexviz.grasp import cfgd_velocities, pgd_velocities, stability_angles
from reflexviz.grasp.geometry import tangent_projection
from reflexviz.grasp.stability import ANTIPODAL, AntipodalStability
from reflexviz.studies.surfaces import Surface, random_surfaces

SHAPES = ("ellipsoid", "superquadric", "torus")
PAPER = {"pgd": {"ellipsoid": 0.01, "superquadric": 0.12, "torus": 0.02},
         "cfgd": {"ellipsoid": 1.00, "superquadric": 0.99, "torus": 0.99}}


def cfgd_literal_velocities(c: np.ndarray, n: np.ndarray, speed: float) -> np.ndarray:
    """Eq. 11 exactly as printed: ẋ₁ = −V_a P₁ ∇_{c₁} φ₂(c₁, c₂, n₁), i.e. with n₁ in
    φ₂'s formula, ∠(n₁, c₁ − c₂). Kept to show that this reading does not reproduce
    Table I; the controller's is ``reflexviz.grasp.cfgd_velocities`` (per tick, its compiled form in
    ``reflexviz.control.kernels``)."""
    g = ANTIPODAL.angle_gradients(c, n)
    # ∠(n_i, c_i − c_j) = π − φ_i, so its gradient in c_i is −∇_{c_i} φ_i.
    own = g[..., [0, 1], [0, 1], :]
    return -speed * tangent_projection(-own, n)


METHODS: dict[str, Callable[[np.ndarray, np.ndarray, float], np.ndarray]] = {
    "pgd": pgd_velocities,
    "cfgd": cfgd_velocities,
    "cfgd_literal": cfgd_literal_velocities,
}


@dataclass(frozen=True)
class DescentSettings:
    """Iteration settings. The step is relative to the grasp width ‖c₂ − c₁‖: the
    gradients have norm 1/width, so a step of ``step`` × width turns the chord by
    about ``step`` radians on any shape, wide or thin (across a torus tube)."""

    step: float = 0.02
    """Largest contact displacement per iteration, as a fraction of the grasp width."""
    threshold_deg: float = 2.0
    """Converged once the mean angle ½(φ₁ + φ₂) is below this."""
    max_iterations: int = 1500


PATIENCE = 500
"""A trial whose best mean angle has not improved by ``PROGRESS`` in this many
iterations is trapped (PGD's local minima, where it chatters in place) and stops."""
PROGRESS = 1e-4

@dataclass
class DescentResult:
    converged: np.ndarray  # (T,) bool
    iterations: np.ndarray  # (T,) int: when it converged, stalled, or the cap
    final_mean_angle: np.ndarray  # (T,) rad
    paths: np.ndarray | None = field(default=None, repr=False)  # (cap+1, T, 2, 3) if kept


def descend(
    surface: Surface,
    c0: np.ndarray,
    method: str,
    settings: DescentSettings = DescentSettings(),
    keep_paths: bool = False,
    function: AntipodalStability = ANTIPODAL,
) -> DescentResult:
    """Move the m contacts ``c0`` (T, m, 3) along ``method``'s field of ``function`` (eq. 10's
    for two; for more, the opposition of two sides of the hand), projecting onto ``surface``
    each step. The step's width is ‖d₁‖, the distance from finger 1's side's centroid to the other
    side's (‖c₂ − c₁‖ for two fingers).

    Only the trials still running are computed: converged and stalled ones are frozen.
    """
    velocity = METHODS[method]
    m = c0.shape[-2]
    if method == "cfgd_literal" and m != 2:
        raise ValueError("eq. 11 read literally is a two-finger field")
    chain = function.chain(m)
    c_all, _ = surface.project(c0)
    trials = c_all.shape[0]
    converged = np.zeros(trials, dtype=bool)
    iterations = np.full(trials, settings.max_iterations)
    final = np.zeros(trials)
    threshold = np.deg2rad(settings.threshold_deg)
    paths = np.empty((settings.max_iterations + 1, trials, m, 3)) if keep_paths else None
    active = np.arange(trials)
    shape = surface
    c, outward = surface.project(c0)
    best = np.full(trials, np.inf)
    last_gain = np.zeros(trials, dtype=int)
    for k in range(settings.max_iterations + 1):
        if paths is not None:
            c_all[active] = c
            paths[k] = c_all
        n = -outward
        mean_angle = np.mean(stability_angles(c, n, function), axis=-1)
        final[active] = mean_angle
        gain = mean_angle < best[active] - PROGRESS
        best[active[gain]] = mean_angle[gain]
        last_gain[active[gain]] = k
        if k == settings.max_iterations:
            break
        width = np.linalg.norm(c[:, 1] - c[:, 0] if m == 2 else chain[0] @ c, axis=-1)[:, None, None]
        v = velocity(c, n, 1.0) if m == 2 else velocity(c, n, 1.0, function)
        moved, moved_out = shape.project(c + settings.step * width**2 * v)
        stalled = k - last_gain[active] > PATIENCE
        hit = mean_angle < threshold
        stop = hit | stalled
        converged[active[hit]] = True
        iterations[active[stop]] = k
        keep = ~stop
        if not keep.any():
            break
        active, shape = active[keep], shape.subset(keep)
        c, outward = moved[keep], moved_out[keep]
    if paths is not None:
        paths = paths[: k + 1]
    return DescentResult(converged=converged, iterations=iterations, final_mean_angle=final, paths=paths)


def convergence_table(
    trials: int = 100,
    seed: int = 0,
    settings: DescentSettings = DescentSettings(),
    methods: tuple[str, ...] = ("pgd", "cfgd"),
    groups: tuple[int, ...] | None = None,
) -> dict:
    """Convergence rates per method and shape, with the same shapes and starts for every method:
    two fingers, or with ``groups`` (each finger's side, e.g. (0, 0, 1): two against one) that
    many fingers under :class:`~reflexviz.grasp.AntipodalStability` of those sides."""
    t0 = time.perf_counter()
    rng = np.random.default_rng(seed)
    function = ANTIPODAL if groups is None else AntipodalStability(groups)
    m = 2 if groups is None else len(groups)
    rates: dict[str, dict[str, float]] = {m: {} for m in methods}
    for shape in SHAPES:
        surface = random_surfaces(shape, rng, trials)
        c0 = surface.random_points(rng, m)
        for method in methods:
            rates[method][shape] = float(np.mean(descend(surface, c0, method, settings, function=function).converged))
    return {"convergence": rates, "trials": trials, "seed": seed, "seconds": time.perf_counter() - t0,
            "groups": list(groups) if groups is not None else None}


def format_table(result: dict) -> str:
    """The measured rates beside the paper's Table I."""
    hand = "" if not result.get("groups") else (
        f", {len(result['groups'])} fingers by side {result['groups']} (the paper's is two fingers)")
    lines = [f"Table I: antipodal convergence over {result['trials']} random trials (seed {result['seed']}){hand}",
             f"{'':14s}" + "".join(f"{s:>22s}" for s in SHAPES),
             f"{'':14s}" + "".join(f"{'here   (paper)':>22s}" for _ in SHAPES)]
    for method, row in result["convergence"].items():
        cells = []
        for shape in SHAPES:
            paper = PAPER.get(method, {}).get(shape)
            ref = f"({paper * 100:3.0f} %)" if paper is not None else "(  -  )"
            cells.append(f"{row[shape] * 100:6.0f} % {ref:>9s}")
        lines.append(f"{method:14s}" + "".join(f"{c:>22s}" for c in cells))
    lines.append(f"{result['seconds']:.2f} s")
    return "\n".join(lines)
