import json

import numpy as np

from reflexviz.cli import main
from reflexviz.studies.surfaces import random_surfaces
from reflexviz.studies.table1 import convergence_table, descend


def test_projection_returns_closest_surface_points():
    rng = np.random.default_rng(0)
    for kind in ("ellipsoid", "superquadric", "torus"):
        s = random_surfaces(kind, rng, 20)
        p0 = s.random_points(rng, 2)
        q = p0 + 0.02 * rng.normal(size=p0.shape)
        p, n = s.project(q)
        np.testing.assert_allclose(np.linalg.norm(n, axis=-1), 1.0)
        # At the foot point the offset is along the normal, and the point is on the surface.
        r = q - p
        np.testing.assert_allclose(np.linalg.norm(np.cross(r, n), axis=-1), 0.0, atol=1e-7)
        p2, _ = s.project(p)
        np.testing.assert_allclose(p2, p, atol=1e-9)


def test_cfgd_beats_pgd_on_every_shape():
    result = convergence_table(trials=25, seed=1)
    for shape, rate in result["convergence"]["cfgd"].items():
        assert rate >= 0.9, shape
        assert rate > result["convergence"]["pgd"][shape] + 0.5, shape


def test_literal_reading_of_eq11_does_not_reproduce_table1():
    rng = np.random.default_rng(2)
    s = random_surfaces("torus", rng, 40)
    c0 = s.random_points(rng, 2)
    literal = descend(s, c0, "cfgd_literal").converged.mean()
    cross = descend(s, c0, "cfgd").converged.mean()
    assert cross >= 0.95 and literal < 0.7


def test_table1_json_cli(capsys, tmp_path):
    assert main(["table1", "--trials", "5", "--seed", "3", "--json", "--out", str(tmp_path)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["trials"] == 5 and out["seed"] == 3
    rates = out["convergence"]
    assert set(rates["pgd"]) == set(rates["cfgd"]) == {"ellipsoid", "superquadric", "torus"}
    assert all(rates["cfgd"][s] > rates["pgd"][s] for s in rates["cfgd"]), rates  # the measured table, not zeros
    assert (tmp_path / "paths.png").stat().st_size > 10_000
