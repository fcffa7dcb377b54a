# SPDX-License-Identifier: LGPL-2.1-or-later
"""Benchmark: medial axis (paper §4.1) and the headless rasterizer on the shared test models.

Run:  /usr/bin/python3 bench/medial_render.py [--models bunny,dragon]

Prints, per model scaled to 100 mm: medial-axis time (interior / exterior) against the time of
scipy's 3D Voronoi diagram of the same samples (the peer: Dey and Zhao's poles need it), the
thickness 2r it reports against an inward ray cast from the same surface points, and the
rasterizer time for a 512² face-id buffer against trimesh ray casting of the same pixels.
Also the analytic radius errors on a box, a cylinder and a torus.
"""

import argparse
import os
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from stressrelief import _paths  # noqa: E402

_paths.add_site_packages()

import numpy as np  # noqa: E402
import trimesh  # noqa: E402
from scipy.spatial import Voronoi  # noqa: E402

from stressrelief.core import medial, medial_poles, render  # noqa: E402

MODELS = os.path.normpath(os.path.join(ROOT, "..", "shared", "models"))


def timed(fn, *a, **k):
    t = time.perf_counter()
    out = fn(*a, **k)
    return out, time.perf_counter() - t


def analytic():
    box = trimesh.creation.box((40.0, 20.0, 10.0))
    ax = medial.medial_axis(box.vertices, box.faces)
    mid = (np.abs(ax.points[:, 0]) < 10) & (np.abs(ax.points[:, 1]) < 3)
    print(f"box 40x20x10    radius err max {np.abs(ax.radius[mid] / 5 - 1).max():.2%}")
    cyl = trimesh.creation.cylinder(radius=5.0, height=60.0, sections=64)
    ax = medial.medial_axis(cyl.vertices, cyl.faces)
    mid = np.abs(ax.points[:, 2]) < 20
    print(f"cylinder r=5    radius err max {np.abs(ax.radius[mid] / 5 - 1).max():.2%}")
    tor = trimesh.creation.torus(20.0, 5.0, major_sections=96, minor_sections=32)
    ax = medial.medial_axis(tor.vertices, tor.faces)
    print(
        f"torus 20/5      radius err max {np.abs(ax.radius / 5 - 1).max():.2%}, "
        f"cycle rank {ax.cycle_rank()}"
    )


def ray_thickness(mesh, points, normals):
    """Distance along the inward normal to the opposite wall (mm), NaN when no hit."""
    origins = points - 1e-4 * normals
    loc, ray_idx, _ = mesh.ray.intersects_location(origins, -normals, multiple_hits=False)
    out = np.full(len(points), np.nan)
    out[ray_idx] = np.linalg.norm(loc - origins[ray_idx], axis=1)
    return out


def bench_model(name):
    m = trimesh.load(os.path.join(MODELS, f"{name}.stl"))
    v = np.asarray(m.vertices, float)
    v = (v - v.min(0)) * (100.0 / np.ptp(v, axis=0).max())
    f = np.asarray(m.faces)
    mesh = trimesh.Trimesh(v, f, process=False)
    ax_in, t_in = timed(medial.medial_axis, v, f)
    ax_out, t_out = timed(medial.medial_axis, v, f, interior=False)
    pts = medial_poles.surface_samples(v, f, 20000, 0)[0]
    _, t_vor = timed(Voronoi, pts)
    print(
        f"{name}: {len(f)} tris, {len(pts)} samples | medial interior {t_in:.1f} s "
        f"({ax_in.n_points} pts, {int(ax_in.junctions.sum())} junction pts, "
        f"cycle rank {ax_in.cycle_rank()}), exterior {t_out:.1f} s ({ax_out.n_points} pts) | "
        f"scipy Voronoi of the samples {t_vor:.1f} s | ratio interior/Voronoi {t_in / t_vor:.2f}"
    )
    rng = np.random.default_rng(0)
    sp, fid = trimesh.sample.sample_surface(mesh, 1000, seed=0)
    normals = mesh.face_normals[fid]
    (ray, t_ray) = timed(ray_thickness, mesh, sp, normals)
    th = medial.thickness_at(ax_in, sp)
    ok = np.isfinite(ray) & (ray > 0)
    ratio = th[ok] / ray[ok]
    print(
        f"  thickness 2r / inward-ray thickness at 1000 surface points: median "
        f"{np.median(ratio):.2f}, p10 {np.percentile(ratio, 10):.2f}, p90 "
        f"{np.percentile(ratio, 90):.2f} (2r <= ray for a true medial ball)"
    )
    del rng
    _, t_r = timed(render.face_id_buffer, v, f, (0, 0, -1), (0, 1, 0), 512)
    _, t_r2 = timed(render.face_id_buffer, v, f, (0, 0, -1), (0, 1, 0), 512)
    # peer: trimesh ray casting of a 128^2 subset of the same pixels, scaled to 512^2
    b = np.array([v.min(0), v.max(0)])
    pix = render.pixel_size_mm(b, 512)
    centre = b.mean(0)
    cols = (np.arange(0, 512, 4) + 0.5 - 256) * pix
    X, Y = np.meshgrid(cols, -cols)
    right, up, fwd = render.camera_basis((0, 0, -1), (0, 1, 0))
    origins = centre + X.ravel()[:, None] * right + Y.ravel()[:, None] * up - 200.0 * fwd
    _, t_ray2 = timed(
        mesh.ray.intersects_first, origins, np.repeat(fwd[None], len(origins), axis=0)
    )
    t_ray512 = t_ray2 * 16
    print(
        f"  face_id_buffer 512^2: {min(t_r, t_r2):.2f} s | trimesh ray cast (128^2 x16) "
        f"{t_ray512:.1f} s | ratio {min(t_r, t_r2) / t_ray512:.3f}  (inward rays {t_ray:.1f} s)"
    )


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--models", default="bunny,dragon")
    args = ap.parse_args()
    analytic()
    for name in args.models.split(","):
        bench_model(name)


if __name__ == "__main__":
    main()
