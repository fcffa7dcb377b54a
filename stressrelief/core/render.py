# SPDX-License-Identifier: LGPL-2.1-or-later
"""Headless z-buffer rasterizer: face-id buffers, the visual profile, and stress pictures.

No display and no OpenGL: triangles are rasterized with numpy, vectorized over triangles and
their candidate pixels (per-triangle bounding boxes expanded with ``np.repeat``, barycentric
inside test, depth test by sorting). Projection is orthographic.

* :func:`face_id_buffer`: which face is visible in each pixel (-1: background).
* :func:`visual_profile`: pixel counts of a set of faces as seen from the paper's n_v = 5 view
  directions (one from above, four at polar angle π/4 around the up axis), paper §4.2, eq. 13.
* :func:`render_scalar_png`: a vertex scalar (e.g. von Mises stress in MPa) interpolated per
  pixel with Lambert shading, a colour legend with labelled ticks, a title, optional markers.

Framing: the view is centred on the bounding box and the image spans its bounding sphere, so a
pixel covers the same area (``pixel_size_mm(bounds, resolution)**2`` mm²) in every view
direction; counts from different views and from a mesh before/after a small change (same
``bounds``) are comparable.
"""

import numpy as np

from stressrelief.core.errors import InputError
from stressrelief.core.triangle_mesh import vertex_normals

N_VIEWS = 5  # paper §4.2: one view from above and four at polar angle pi/4
VIEW_POLAR_ANGLE_RAD = np.pi / 4.0
MAX_CANDIDATES = 4_000_000  # candidate pixels per rasterization chunk (memory bound)
TITLE_HEIGHT_PX = 28
LEGEND_WIDTH_PX = 120
BACKGROUND = (255, 255, 255)
NAN_COLOUR = (160, 160, 160)

# Turbo colormap (A. Mikhailov, Google 2019, Apache-2.0), 33 samples, linearly interpolated:
# perceptually ordered dark blue -> green -> yellow -> dark red (high stress is red)
_TURBO = np.array(
    [
        [0.1900, 0.0718, 0.2322],
        [0.2250, 0.1635, 0.4510],
        [0.2511, 0.2524, 0.6337],
        [0.2682, 0.3382, 0.7805],
        [0.2763, 0.4212, 0.8912],
        [0.2754, 0.5011, 0.9659],
        [0.2586, 0.5796, 0.9988],
        [0.2138, 0.6589, 0.9796],
        [0.1584, 0.7355, 0.9231],
        [0.1117, 0.8057, 0.8452],
        [0.0927, 0.8655, 0.7623],
        [0.1201, 0.9119, 0.6866],
        [0.1966, 0.9490, 0.5947],
        [0.3051, 0.9770, 0.4899],
        [0.4278, 0.9942, 0.3857],
        [0.5466, 0.9991, 0.2958],
        [0.6436, 0.9900, 0.2336],
        [0.7260, 0.9647, 0.2064],
        [0.8047, 0.9245, 0.2046],
        [0.8753, 0.8727, 0.2155],
        [0.9330, 0.8124, 0.2267],
        [0.9732, 0.7468, 0.2254],
        [0.9931, 0.6741, 0.2035],
        [0.9959, 0.5870, 0.1690],
        [0.9836, 0.4929, 0.1285],
        [0.9580, 0.3996, 0.0883],
        [0.9211, 0.3149, 0.0548],
        [0.8742, 0.2453, 0.0330],
        [0.8161, 0.1846, 0.0181],
        [0.7462, 0.1310, 0.0085],
        [0.6645, 0.0844, 0.0042],
        [0.5710, 0.0447, 0.0053],
        [0.4796, 0.0158, 0.0106],
    ]
)


def colormap(t):
    """Turbo colours (…,3) uint8 for values ``t`` in [0, 1] (clipped)."""
    t = np.clip(np.asarray(t, dtype=np.float64), 0.0, 1.0)
    x = t * (len(_TURBO) - 1)
    i = np.minimum(np.floor(x).astype(np.int64), len(_TURBO) - 2)
    w = (x - i)[..., None]
    rgb = (1.0 - w) * _TURBO[i] + w * _TURBO[i + 1]
    return np.round(255.0 * rgb).astype(np.uint8)


# ----------------------------------------------------------------------------------------------
# camera


def _unit(v, name="vector"):
    v = np.asarray(v, dtype=np.float64).ravel()
    n = np.linalg.norm(v)
    if v.shape != (3,) or not np.isfinite(n) or n == 0.0:
        raise InputError(f"The {name} must be a non-zero 3D direction, got {v.tolist()}.")
    return v / n


def camera_basis(view_dir, up=(0.0, 0.0, 1.0)):
    """(right, image-up, forward) unit vectors for a camera looking along ``view_dir``."""
    f = _unit(view_dir, "view direction")
    u = _unit(up, "up direction")
    right = np.cross(f, u)
    if np.linalg.norm(right) < 1e-6:  # looking along the up axis: pick a stable image-up
        helper = np.eye(3)[np.argmin(np.abs(u))]
        right = np.cross(f, np.cross(u, helper))
    right /= np.linalg.norm(right)
    return right, np.cross(right, f), f


def view_directions(up=(0.0, 0.0, 1.0)):
    """(5,3) view directions (camera looks along them) of the visual profile, paper §4.2:
    straight down from above, then four from polar angle π/4, 90° apart around ``up``."""
    u = _unit(up, "up direction")
    helper = np.eye(3)[np.argmin(np.abs(u))]
    e1 = np.cross(u, helper)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(u, e1)
    phi = np.arange(4) * (np.pi / 2.0)
    s, c = np.sin(VIEW_POLAR_ANGLE_RAD), np.cos(VIEW_POLAR_ANGLE_RAD)
    eye = c * u + s * (np.cos(phi)[:, None] * e1 + np.sin(phi)[:, None] * e2)
    return -np.vstack([u, eye])  # the camera looks from the eye towards the object


def _bounds(vertices, bounds):
    b = np.asarray(bounds if bounds is not None else [vertices.min(0), vertices.max(0)], float)
    if b.shape != (2, 3) or not np.isfinite(b).all():
        raise InputError("bounds must be [[xmin, ymin, zmin], [xmax, ymax, zmax]] in mm.")
    return b


def pixel_size_mm(bounds, resolution):
    """Edge length (mm) of one pixel: the image spans the bounding sphere of ``bounds``."""
    b = np.asarray(bounds, dtype=np.float64)
    radius = 0.5 * np.linalg.norm(b[1] - b[0])
    return 2.0 * max(radius, 1e-12) / int(resolution)


def _check_mesh(vertices, faces):
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces)
    if v.ndim != 2 or v.shape[1] != 3 or not len(v) or not np.isfinite(v).all():
        raise InputError("Rendering needs (N,3) finite vertex coordinates in mm.")
    if f.ndim != 2 or f.shape[1] != 3 or not np.issubdtype(f.dtype, np.integer):
        raise InputError("Rendering needs (M,3) integer triangle indices.")
    if len(f) and (f.min() < 0 or f.max() >= len(v)):
        raise InputError("Rendering: a face index is out of range.")
    return v, f.astype(np.int64)


def project(points, view_dir, up, resolution, bounds):
    """Pixel coordinates (x: column, y: row from the top, both continuous) and depth (mm,
    larger = farther from the camera) of 3D points (…,3) in mm."""
    right, img_up, fwd = camera_basis(view_dir, up)
    b = np.asarray(bounds, dtype=np.float64)
    centre = 0.5 * (b[0] + b[1])
    pix = pixel_size_mm(b, resolution)
    rel = np.asarray(points, dtype=np.float64) - centre
    half = 0.5 * int(resolution)
    x = rel @ right / pix + half
    y = half - rel @ img_up / pix
    return x, y, rel @ fwd


# ----------------------------------------------------------------------------------------------
# rasterizer


def rasterize(vertices, faces, view_dir, up=(0.0, 0.0, 1.0), resolution=256, bounds=None):
    """Z-buffer rasterization. Returns (face_id (H,W) int, -1 empty; barycentric (H,W,3);
    depth (H,W) mm, inf empty). A pixel is covered when its centre is inside the triangle."""
    v, f = _check_mesh(vertices, faces)
    res = int(resolution)
    if res < 1:
        raise InputError("The resolution must be at least 1 pixel.")
    b = _bounds(v, bounds)
    x, y, z = project(v, view_dir, up, res, b)
    n_pix = res * res
    best_depth = np.full(n_pix, np.inf)
    best_face = np.full(n_pix, -1, dtype=np.int64)
    best_bary = np.zeros((n_pix, 3))
    if not len(f):
        return (
            best_face.reshape(res, res),
            best_bary.reshape(res, res, 3),
            best_depth.reshape(res, res),
        )
    tx, ty, tz = x[f], y[f], z[f]
    area2 = (tx[:, 1] - tx[:, 0]) * (ty[:, 2] - ty[:, 0]) - (tx[:, 2] - tx[:, 0]) * (
        ty[:, 1] - ty[:, 0]
    )
    # candidate pixel centres (i + 0.5) inside each triangle's bounding box
    c0 = np.clip(np.ceil(tx.min(1) - 0.5), 0, res).astype(np.int64)
    c1 = np.clip(np.floor(tx.max(1) - 0.5), -1, res - 1).astype(np.int64)
    r0 = np.clip(np.ceil(ty.min(1) - 0.5), 0, res).astype(np.int64)
    r1 = np.clip(np.floor(ty.max(1) - 0.5), -1, res - 1).astype(np.int64)
    w = np.maximum(c1 - c0 + 1, 0)
    h = np.maximum(r1 - r0 + 1, 0)
    count = np.where(np.abs(area2) > 1e-12, w * h, 0)
    live = np.flatnonzero(count)
    cum = np.cumsum(count[live])
    start = 0
    while start < len(live):  # chunks of triangles bounded by MAX_CANDIDATES pixels
        base = cum[start - 1] if start else 0
        stop = max(int(np.searchsorted(cum, base + MAX_CANDIDATES, side="right")), start + 1)
        tri = live[start:stop]
        n = count[tri]
        t = np.repeat(tri, n)
        k = np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n)
        col = c0[t] + k % w[t]
        row = r0[t] + k // w[t]
        px, py = col + 0.5, row + 0.5
        X, Y = tx[t], ty[t]
        inv = 1.0 / area2[t]
        b0 = ((X[:, 1] - px) * (Y[:, 2] - py) - (X[:, 2] - px) * (Y[:, 1] - py)) * inv
        b1 = ((X[:, 2] - px) * (Y[:, 0] - py) - (X[:, 0] - px) * (Y[:, 2] - py)) * inv
        b2 = 1.0 - b0 - b1
        eps = -1e-9
        inside = (b0 >= eps) & (b1 >= eps) & (b2 >= eps)
        t, b0, b1, b2 = t[inside], b0[inside], b1[inside], b2[inside]
        pix = (row * res + col)[inside]
        depth = b0 * tz[t, 0] + b1 * tz[t, 1] + b2 * tz[t, 2]
        # nearest fragment per pixel in this chunk, then the depth test against the buffer
        order = np.lexsort((depth, pix))
        pix, depth = pix[order], depth[order]
        first = np.ones(len(pix), bool)
        first[1:] = pix[1:] != pix[:-1]
        sel = order[first]
        pix, depth = pix[first], depth[first]
        closer = depth < best_depth[pix]
        p = pix[closer]
        best_depth[p] = depth[closer]
        best_face[p] = t[sel[closer]]
        best_bary[p] = np.column_stack([b0, b1, b2])[sel[closer]]
        start = stop
    return (
        best_face.reshape(res, res),
        best_bary.reshape(res, res, 3),
        best_depth.reshape(res, res),
    )


def face_id_buffer(vertices, faces, view_dir, up=(0.0, 0.0, 1.0), resolution=256, bounds=None):
    """(H,W) int: index of the face visible in each pixel, -1 where the background shows."""
    return rasterize(vertices, faces, view_dir, up, resolution, bounds)[0]


def visual_profile(
    vertices,
    faces,
    face_mask,
    up=(0.0, 0.0, 1.0),
    resolution=256,
    bounds=None,
    return_total=False,
):
    """Visible pixel counts of the faces in ``face_mask`` from the n_v = 5 views (paper §4.2,
    eq. 13): (5,) int. ``face_mask`` is a (M,) bool mask or an array of face indices.

    Only pixels where a masked face is the *visible* one count (occluded parts do not).
    With ``return_total=True`` also returns the (5,) counts of the whole object (r_o of eq. 13).
    Pass the same ``bounds`` when comparing meshes (e.g. before/after thickening).
    """
    v, f = _check_mesh(vertices, faces)
    mask = np.zeros(len(f), bool)
    fm = np.asarray(face_mask)
    if fm.dtype == bool:
        if fm.shape != (len(f),):
            raise InputError("face_mask must have one boolean per face.")
        mask = fm
    elif len(fm):
        mask[fm.astype(np.int64)] = True
    b = _bounds(v, bounds)
    counts = np.zeros(N_VIEWS, dtype=np.int64)
    totals = np.zeros(N_VIEWS, dtype=np.int64)
    for i, d in enumerate(view_directions(up)):  # loop over the 5 views
        ids = face_id_buffer(v, f, d, up, resolution, b)
        seen = ids[ids >= 0]
        totals[i] = len(seen)
        counts[i] = int(mask[seen].sum())
    return (counts, totals) if return_total else counts


# ----------------------------------------------------------------------------------------------
# pictures


def legend_bar_box(resolution):
    """(left, top, right, bottom) pixel box of the colour bar in a picture of ``resolution``;
    the top row shows the colour of vmax, the bottom row the colour of vmin."""
    res = int(resolution)
    left = res + 16
    return left, TITLE_HEIGHT_PX + 24, left + 22, TITLE_HEIGHT_PX + res - 16


def render_scalar_image(
    vertices,
    faces,
    vertex_values,
    vmin,
    vmax,
    view_dir=(-1.0, -1.0, -0.8),
    up=(0.0, 0.0, 1.0),
    resolution=512,
    title="",
    legend_label="MPa",
    markers=None,
    bounds=None,
):
    """PIL image of a vertex scalar on the mesh (e.g. von Mises stress in MPa). Values are
    interpolated per pixel (Gouraud), coloured with Turbo between ``vmin`` and ``vmax``, shaded
    (Lambert); a legend bar with labelled ticks sits on the right. ``markers``: optional (K,3)
    points in mm drawn as dots (e.g. grip sites).
    Image size: (resolution + LEGEND_WIDTH_PX) x (resolution + TITLE_HEIGHT_PX) pixels."""
    from PIL import Image, ImageDraw

    v, f = _check_mesh(vertices, faces)
    values = np.asarray(vertex_values, dtype=np.float64).ravel()
    if values.shape != (len(v),):
        raise InputError("render: vertex_values must have one value per vertex.")
    lo, hi = float(vmin), float(vmax)
    if not np.isfinite([lo, hi]).all():
        raise InputError("render: vmin and vmax must be finite numbers.")
    if hi <= lo:
        hi = lo + max(abs(lo), 1.0) * 1e-6
    res = int(resolution)
    b = _bounds(v, bounds)
    face_id, bary, _ = rasterize(v, f, view_dir, up, res, b)
    hit = face_id >= 0
    fid = face_id[hit]
    corners = f[fid]
    val = np.einsum("ij,ij->i", bary[hit], values[corners])
    rgb = colormap((val - lo) / (hi - lo)).astype(np.float64)
    rgb[~np.isfinite(val)] = NAN_COLOUR
    # Lambert shading with a head light, interpolated vertex normals (two-sided)
    _, _, fwd = camera_basis(view_dir, up)
    n = np.einsum("ij,ijk->ik", bary[hit], vertex_normals(v, f)[corners])
    n /= np.maximum(np.linalg.norm(n, axis=1), 1e-300)[:, None]
    shade = 0.35 + 0.65 * np.abs(n @ fwd)
    body = np.empty((res, res, 3), dtype=np.uint8)
    body[...] = BACKGROUND
    body[hit] = np.clip(rgb * shade[:, None], 0, 255).astype(np.uint8)

    canvas = Image.new("RGB", (res + LEGEND_WIDTH_PX, res + TITLE_HEIGHT_PX), BACKGROUND)
    canvas.paste(Image.fromarray(body), (0, TITLE_HEIGHT_PX))
    draw = ImageDraw.Draw(canvas)
    if title:
        draw.text((8, 8), str(title), fill=(0, 0, 0))
    # colour legend: vmax at the top
    left, top, right, bottom = legend_bar_box(res)
    rows = np.arange(top, bottom + 1)
    t = 1.0 - (rows - top) / max(bottom - top, 1)
    bar = np.repeat(colormap(t)[:, None, :], right - left + 1, axis=1)
    canvas.paste(Image.fromarray(bar), (left, top))
    draw.rectangle((left - 1, top - 1, right + 1, bottom + 1), outline=(0, 0, 0))
    draw.text((left - 4, top - 18), str(legend_label), fill=(0, 0, 0))
    for frac in np.linspace(0.0, 1.0, 6):
        yy = int(round(bottom - frac * (bottom - top)))
        draw.line((right + 1, yy, right + 5, yy), fill=(0, 0, 0))
        draw.text((right + 8, yy - 5), f"{lo + frac * (hi - lo):.3g}", fill=(0, 0, 0))
    if markers is not None and len(markers):
        mx, my, _ = project(np.atleast_2d(markers), view_dir, up, res, b)
        for px, py in zip(mx, my + TITLE_HEIGHT_PX):  # loop over a few markers (grip sites)
            draw.ellipse((px - 5, py - 5, px + 5, py + 5), fill=(255, 0, 255), outline=(0, 0, 0))
    return canvas


def render_scalar_png(path, vertices, faces, vertex_values, vmin, vmax,
                      view_dir=(-1.0, -1.0, -0.8), **options):
    """Write a PNG of :func:`render_scalar_image` (same arguments; ``options``: ``up``,
    ``resolution``, ``title``, ``legend_label``, ``markers``, ``bounds``) and return ``path``."""
    img = render_scalar_image(vertices, faces, vertex_values, vmin, vmax, view_dir, **options)
    img.save(path, format="PNG")
    return path
