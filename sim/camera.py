"""Simulated wrist camera: a z-buffered OpenCV rendering of the scenario (pure, no I/O).

Pinhole camera with ``shared.robot.camera_matrix()`` (320 x 240). Camera frame: z = optical
axis, x = image u (right), y = image v (down); pixel centres at integer coordinates (the
OpenCV convention, so ``project_point`` and image moments agree).

What is drawn (docs/perception.md has the colours and why):

* floor with a 0.5 m tile texture, walls (``WALL_HEIGHT``) and a ceiling colour above them;
* box obstacles as solid boxes (top and sides, Lambert-shaded) with dark edges: tables, the
  place box;
* circle obstacles as shaded vertical cylinders (pillars);
* graspable objects as bluish cylinders (or, shape "box", bluish boxes) with a white cap (top) and the **green marker band**
  (``shared.robot.MARKER_BAND_HEIGHT`` high, centred ``GraspObject.grasp_height`` (default ``shared.robot.marker_height(height)``)
  above the base), whose outline comes from ``shared.marker_geometry`` — the model
  perception derives its desired features from;
* a slight optical blur and Gaussian pixel noise from the caller's seeded generator.

Movers (people) are not drawn: the camera looks at the table during the final approach.
Each surface is filled with ``cv2.fillPoly`` and depth-tested per pixel against a z-buffer,
so occlusion is right whatever the viewpoint.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from shared.geometry import invert
from shared.marker_geometry import marker_centre, project_points, visible_band_outline
from shared.robot import CAMERA_HEIGHT, CAMERA_WIDTH, MARKER_BAND_HEIGHT, camera_matrix
from shared.scenario import WALL_HEIGHT

# walls are drawn WALL_HEIGHT high (shared.scenario); above them is the ceiling colour
FLOOR_TILE = 0.5  # m, floor tile edge
NEAR = 0.01  # m, near clipping plane (camera z)
NOISE_SIGMA = 3.0  # grey levels, pixel noise (a Fire-i at indoor gain is about this noisy)
BLUR_SIGMA = 0.6  # px, optics and Bayer interpolation
LIGHT_DIR = np.array([0.3, -0.4, 0.87]) / np.linalg.norm([0.3, -0.4, 0.87])  # towards the light
AMBIENT = 0.55  # share of light that does not depend on the surface normal

# BGR colours. The marker green is the only saturated green in the scene (hue 60 in OpenCV).
MARKER_BGR = (40, 185, 45)
OBJECT_BODY_BGR = (190, 140, 90)  # a bluish bottle
OBJECT_CAP_BGR = (225, 225, 225)
BOX_BGR = (70, 100, 140)  # wood / cardboard
BOX_EDGE_BGR = (25, 35, 50)
PILLAR_BGR = (150, 150, 160)
WALL_BGR = (160, 175, 190)
CEILING_BGR = (205, 205, 205)
FLOOR_BGR = ((105, 110, 115), (135, 135, 128))
FLOOR_GROUT_BGR = (80, 80, 80)
FLOOR_GROUT_WIDTH = 0.01  # m


class CameraModel:
    """Intrinsics and the per-pixel ray grid (camera frame, z = 1) of an image size."""

    def __init__(self, K: np.ndarray | None = None, width: int = CAMERA_WIDTH, height: int = CAMERA_HEIGHT):
        self.K = camera_matrix() if K is None else np.asarray(K, dtype=float)
        self.width, self.height = width, height
        u, v = np.meshgrid(np.arange(width, dtype=float), np.arange(height, dtype=float))
        pix = np.stack([u, v, np.ones_like(u)], axis=-1)
        self.rays = pix @ np.linalg.inv(self.K).T  # (H, W, 3) with z = 1: t along a ray is depth
        # Rays through the centres of 2x2 pixel blocks, for the half-resolution background.
        self.half_rays = cv2.resize(self.rays.astype(np.float32), (width // 2, height // 2), interpolation=cv2.INTER_AREA)


_DEFAULT_MODEL: CameraModel | None = None


def _default_model() -> CameraModel:
    # The ray grid is a constant of the camera; build it once, not per frame.
    global _DEFAULT_MODEL
    if _DEFAULT_MODEL is None:
        _DEFAULT_MODEL = CameraModel()
    return _DEFAULT_MODEL


def project_point(T_world_camera: np.ndarray, p_world, K: np.ndarray | None = None) -> tuple[float, float]:
    """Pixel (u, v) of a world point through the wrist camera at T_world_camera (4, 4).

    Raises:
        services.perception.exceptions.GeometryError: the point is behind the camera.
    """
    uv = project_points(camera_matrix() if K is None else K, T_world_camera, np.asarray(p_world, dtype=float))
    return float(uv[0, 0]), float(uv[0, 1])


class _Frame:
    """One rendering in progress: colour buffer, z-buffer, camera pose."""

    def __init__(self, model: CameraModel, T_world_camera: np.ndarray):
        self.model = model
        self.T = np.asarray(T_world_camera, dtype=float)
        self.T_inv = invert(self.T)
        self.eye = self.T[:3, 3]
        self.R = self.T[:3, :3]
        self.image = np.zeros((model.height, model.width, 3), dtype=np.float32)
        self.depth = np.full((model.height, model.width), np.inf, dtype=np.float32)

    def to_camera(self, pts_world: np.ndarray) -> np.ndarray:
        return pts_world @ self.T_inv[:3, :3].T + self.T_inv[:3, 3]

    def project_bbox(self, pts_world: np.ndarray):
        """(bbox slices, pixel coordinates (N, 2)) of a world polygon clipped at NEAR; None if unseen."""
        cam = _clip_near(self.to_camera(pts_world))
        if len(cam) < 3:
            return None
        uv = cam[:, :2] / cam[:, 2:3] * np.array([self.model.K[0, 0], self.model.K[1, 1]]) + self.model.K[:2, 2]
        u0 = max(int(math.floor(uv[:, 0].min())) - 1, 0)
        u1 = min(int(math.ceil(uv[:, 0].max())) + 2, self.model.width)
        v0 = max(int(math.floor(uv[:, 1].min())) - 1, 0)
        v1 = min(int(math.ceil(uv[:, 1].max())) + 2, self.model.height)
        if u0 >= u1 or v0 >= v1:
            return None
        return (slice(v0, v1), slice(u0, u1)), uv

    def polygon_mask(self, pts_world: np.ndarray):
        """(bbox slices, boolean mask, outline in 1/16 px) of a world polygon's projection; None if unseen."""
        projected = self.project_bbox(pts_world)
        if projected is None:
            return None
        region, uv = projected
        v0, v1, u0, u1 = region[0].start, region[0].stop, region[1].start, region[1].stop
        local = np.round((uv - [u0, v0]) * 16.0).astype(np.int32)
        mask = np.zeros((v1 - v0, u1 - u0), dtype=np.uint8)
        cv2.fillPoly(mask, [local], 1, lineType=cv2.LINE_8, shift=4)
        return region, mask.astype(bool), local

    def draw(self, region, mask: np.ndarray, depth: np.ndarray, colour: np.ndarray) -> None:
        """Write colour (mask pixels, 3) where depth is positive and nearer than the z-buffer."""
        zbuf = self.depth[region]
        win = mask & (depth > NEAR) & (depth < zbuf)
        np.copyto(zbuf, depth, where=win, casting="unsafe")
        np.copyto(self.image[region], colour, where=win[..., None], casting="unsafe")

    def draw_sparse(self, region, mask: np.ndarray, depth: np.ndarray, colour: np.ndarray) -> None:
        """``draw`` for a mask of few pixels (an outline): the same test, on those pixels only."""
        rows, cols = np.nonzero(mask)
        rows, cols = rows + region[0].start, cols + region[1].start
        d = depth[rows - region[0].start, cols - region[1].start]
        win = (d > NEAR) & (d < self.depth[rows, cols])
        rows, cols = rows[win], cols[win]
        self.depth[rows, cols] = d[win]
        self.image[rows, cols] = colour

    def plane_depth(self, region, point_world, normal_world) -> np.ndarray:
        """Depth (camera z) along each ray of a region to a plane."""
        n_cam = self.R.T @ normal_world
        p_cam = self.to_camera(np.asarray(point_world, dtype=float)[None])[0]
        denom = self.model.rays[region] @ n_cam
        with np.errstate(divide="ignore", invalid="ignore"):
            t = float(n_cam @ p_cam) / denom
        return np.where(np.abs(denom) > 1e-12, t, np.inf)

    def world_rays(self, region=None, rays=None) -> np.ndarray:
        if rays is None:
            rays = self.model.rays if region is None else self.model.rays[region]
        return rays @ self.R.T.astype(rays.dtype)


def _clip_near(cam: np.ndarray) -> np.ndarray:
    """Sutherland-Hodgman clip of a polygon (N, 3) in the camera frame to z >= NEAR."""
    z = cam[:, 2]
    if z.min() >= NEAR:
        return cam  # wholly in front: the loop below would keep every vertex
    if z.max() < NEAR:
        return np.zeros((0, 3))  # wholly behind: it would keep none
    out = []
    n = len(cam)
    for i in range(n):
        a, b = cam[i], cam[(i + 1) % n]
        a_in, b_in = a[2] >= NEAR, b[2] >= NEAR
        if a_in:
            out.append(a)
        if a_in != b_in:
            t = (NEAR - a[2]) / (b[2] - a[2])
            out.append(a + t * (b - a))
    return np.array(out) if out else np.zeros((0, 3))


def _shade(colour, normal_world) -> np.ndarray:
    """Lambert shading of a base colour: AMBIENT plus the diffuse share along LIGHT_DIR."""
    lambert = np.clip(np.asarray(normal_world) @ LIGHT_DIR, 0.0, 1.0)
    factor = AMBIENT + (1.0 - AMBIENT) * lambert
    return np.asarray(colour, dtype=np.float32) * np.asarray(factor, dtype=np.float32)[..., None]


def _draw_background(frame: _Frame, walls) -> None:
    """Floor (tiled), walls and ceiling, ray-cast per pixel of the half-resolution grid.

    The background carries no feature perception measures, so it is cast on a grid half the
    size (4x fewer rays) and scaled up; objects are then drawn at full resolution on top.
    Every pixel gets an index into a small colour table (the two tiles, grout, ceiling, one
    shade per wall) and one lookup paints the grid: no boolean gathers and scatters per surface.
    The arithmetic per pixel is the reference's (tests/sim/reference_camera.py).
    """
    d = frame.world_rays(rays=frame.model.half_rays)
    eye = frame.eye.astype(np.float32)
    dx, dy, dz = d[..., 0], d[..., 1], d[..., 2]
    below = dz < -1e-6
    with np.errstate(divide="ignore", invalid="ignore"):
        t_floor = np.where(below, -eye[2] / np.where(below, dz, np.float32(-1.0)), np.float32(np.inf))
    t_on = np.where(below, t_floor, np.float32(0.0))  # finite everywhere, so no inf * 0 below
    x_tiles = (eye[0] + t_on * dx) / FLOOR_TILE  # floor point in tile units
    y_tiles = (eye[1] + t_on * dy) / FLOOR_TILE
    tile_x, tile_y = np.floor(x_tiles), np.floor(y_tiles)
    frac_x, frac_y = (x_tiles - tile_x) * FLOOR_TILE, (y_tiles - tile_y) * FLOOR_TILE
    lo, hi = FLOOR_GROUT_WIDTH, FLOOR_TILE - FLOOR_GROUT_WIDTH
    grout = (frac_x < lo) | (frac_x > hi) | (frac_y < lo) | (frac_y > hi)
    checker = (tile_x + tile_y).astype(np.int32) & 1  # (tx + ty) mod 2, negative tiles too
    # colour table: 0, 1 the tiles, 2 grout, 3 ceiling, 4 + i wall i
    index = np.where(below, np.where(grout, 2, checker), 3)
    table: list = [*FLOOR_BGR, FLOOR_GROUT_BGR, CEILING_BGR]
    depth = t_floor
    for wall in walls:
        a, b = np.asarray(wall.start, dtype=np.float32), np.asarray(wall.end, dtype=np.float32)
        region = _half_region(frame, np.array([[a[0], a[1], 0.0], [b[0], b[1], 0.0],
                                                [b[0], b[1], WALL_HEIGHT], [a[0], a[1], WALL_HEIGHT]]))
        if region is None:
            continue  # behind the camera or outside the image: no ray of the grid can hit it
        rdx, rdy, rdz, rdepth = dx[region], dy[region], dz[region], depth[region]
        e = b - a
        w = a - eye[:2]
        det = -rdx * e[1] + e[0] * rdy
        ok = np.abs(det) > 1e-9
        safe = np.where(ok, det, np.float32(1.0))
        t = (-w[0] * e[1] + e[0] * w[1]) / safe
        s = (rdx * w[1] - rdy * w[0]) / safe
        z = eye[2] + t * rdz
        hit = ok & (t > NEAR) & (s >= 0.0) & (s <= 1.0) & (z >= 0.0) & (z <= WALL_HEIGHT) & (t < rdepth)
        normal = np.array([-e[1], e[0], 0.0]) / max(float(np.linalg.norm(e)), 1e-12)
        if normal[:2] @ (eye[:2] - a) < 0.0:
            normal = -normal
        depth[region] = np.where(hit, t, rdepth)
        index[region] = np.where(hit, len(table), index[region])
        table.append(_shade(WALL_BGR, normal))
    colour = np.asarray(table, dtype=np.float32)[index]
    size = (frame.model.width, frame.model.height)
    frame.image[:] = cv2.resize(colour, size, interpolation=cv2.INTER_LINEAR)
    # Nearest for depth: interpolating across a wall/floor edge would invent surfaces.
    frame.depth[:] = cv2.resize(np.minimum(depth, 1e6).astype(np.float32), size, interpolation=cv2.INTER_NEAREST)


def _half_region(frame: _Frame, pts_world: np.ndarray):
    """Slices of the half-resolution grid that can see a world polygon (with a margin), or None.

    Half-grid pixel (i, j) looks along the ray of full-resolution pixel (2j + 0.5, 2i + 0.5)."""
    projected = frame.project_bbox(pts_world)
    if projected is None:
        return None
    (rows, cols), _ = projected
    h, w = frame.model.height // 2, frame.model.width // 2
    r0, r1 = max((rows.start - 1) // 2 - 1, 0), min(rows.stop // 2 + 2, h)
    c0, c1 = max((cols.start - 1) // 2 - 1, 0), min(cols.stop // 2 + 2, w)
    if r0 >= r1 or c0 >= c1:
        return None
    return slice(r0, r1), slice(c0, c1)


def _draw_box(frame: _Frame, obstacle) -> None:
    """A box obstacle: its visible sides and top, shaded, with dark edges."""
    corners = np.asarray(obstacle.corners(), dtype=float)
    h = float(obstacle.height)
    bottom = np.column_stack([corners, np.zeros(4)])
    top = np.column_stack([corners, np.full(4, h)])
    centre = np.array([*np.asarray(obstacle.center, dtype=float), h / 2.0])
    faces = [top]
    for i in range(4):
        j = (i + 1) % 4
        faces.append(np.array([bottom[i], bottom[j], top[j], top[i]]))
    for face in faces:
        face_centre = face.mean(axis=0)
        normal = face_centre - centre
        normal = normal / np.linalg.norm(normal)
        if normal @ (frame.eye - face_centre) <= 0.0:
            continue  # back face
        filled = frame.polygon_mask(face)
        if filled is None:
            continue
        region, mask, outline = filled
        depth = frame.plane_depth(region, face_centre, normal)
        frame.draw(region, mask, depth, _shade(BOX_BGR, normal))
        edge = np.zeros(mask.shape, dtype=np.uint8)
        cv2.polylines(edge, [outline], True, 1, 1, lineType=cv2.LINE_8, shift=4)
        # Edges are drawn a hair in front of the face so the face's own depth does not hide them.
        frame.draw_sparse(region, edge.astype(bool), depth - 1e-4, np.asarray(BOX_EDGE_BGR, dtype=np.float32))


def _draw_cylinder(frame: _Frame, axis_xy, radius: float, bands) -> None:
    """The side of a vertical cylinder, ray-cast per pixel, coloured by height and shaded by normal.

    bands: [(z_low, z_high, colour)] from bottom to top. Each pixel ray inside the bounding box
    of the visible outline is intersected with the cylinder exactly; a pixel belongs to the
    surface when its ray hits it at a height inside a band. Sampling at the pixel centre makes
    the pixel count of every band (the marker's area) an unbiased estimate of its true area.
    """
    z_min, z_max = bands[0][0], bands[-1][1]
    if z_max <= z_min:
        return
    axis_xy = np.asarray(axis_xy, dtype=float)
    projected = frame.project_bbox(visible_band_outline(axis_xy, radius, z_min, z_max, frame.eye))
    if projected is None:
        return
    region, _ = projected
    d = frame.world_rays(region)
    offset = frame.eye[:2] - axis_xy
    a = d[..., 0] ** 2 + d[..., 1] ** 2
    b = 2.0 * (d[..., :2] @ offset.astype(d.dtype))
    c = float(offset @ offset) - radius**2
    disc = b * b - 4.0 * a * c
    hit = (disc >= 0.0) & (a > 1e-12)
    with np.errstate(divide="ignore", invalid="ignore"):  # misses carry t = inf; they are masked out
        t = np.where(hit, (-b - np.sqrt(np.maximum(disc, 0.0))) / (2.0 * a), np.inf)
        z = frame.eye[2] + t * d[..., 2]
        hit_xy = frame.eye[:2] + t[..., None] * d[..., :2]
        normal_xy = np.nan_to_num((hit_xy - axis_xy) / radius)
    # _shade's factor, once for every band (the normal is horizontal: no z term)
    lambert = np.clip(normal_xy[..., 0] * LIGHT_DIR[0] + normal_xy[..., 1] * LIGHT_DIR[1], 0.0, 1.0)
    factor = (AMBIENT + (1.0 - AMBIENT) * lambert).astype(np.float32)[..., None]
    # One draw for every band: each pixel takes the colour of the first band holding its height, as
    # drawing the bands one after another would give (a later band never wins the depth test there).
    drawn = np.zeros(hit.shape, dtype=bool)
    band = np.zeros(hit.shape, dtype=np.intp)
    table = np.asarray([colour for _, _, colour in bands], dtype=np.float32)
    for i in reversed(range(len(bands))):
        z_low, z_high, _ = bands[i]
        if z_high > z_low:
            inside = (z >= z_low) & (z < z_high)
            band[inside] = i
            drawn |= inside
    frame.draw(region, hit & drawn, t, table[band] * factor)


_CAP_ANGLES = np.linspace(0.0, 2.0 * math.pi, 48, endpoint=False)  # the cap is a 48-gon
_CAP_COS, _CAP_SIN = np.cos(_CAP_ANGLES), np.sin(_CAP_ANGLES)


def _draw_cap(frame: _Frame, axis_xy, radius: float, z: float, colour) -> None:
    """The top disk of a vertical cylinder, when the camera is above it."""
    if frame.eye[2] <= z:
        return
    disk = np.column_stack([axis_xy[0] + radius * _CAP_COS, axis_xy[1] + radius * _CAP_SIN, np.full(_CAP_COS.size, z)])
    filled = frame.polygon_mask(disk)
    if filled is None:
        return
    region, mask, _ = filled
    up = np.array([0.0, 0.0, 1.0])
    frame.draw(region, mask, frame.plane_depth(region, disk[0], up), _shade(colour, up))


def _horizontal_distance(frame: _Frame, axis_xy) -> float:
    return float(np.hypot(*(frame.eye[:2] - np.asarray(axis_xy, dtype=float))))


def _draw_object(frame: _Frame, base: np.ndarray, radius: float, height: float, marker: float | None = None) -> None:
    """A graspable object: body below and above the green band, the band, the cap."""
    axis_xy = base[:2]
    if _horizontal_distance(frame, axis_xy) <= radius * 1.001:
        return  # the camera is inside the object (a collision); nothing sensible to draw
    centre_z = marker_centre(base, height, marker)[2]
    band_low, band_high = centre_z - MARKER_BAND_HEIGHT / 2.0, centre_z + MARKER_BAND_HEIGHT / 2.0
    top = base[2] + height
    band_low, band_high = max(band_low, base[2]), min(band_high, top)
    _draw_cylinder(frame, axis_xy, radius, [(base[2], band_low, OBJECT_BODY_BGR), (band_low, band_high, MARKER_BGR),
                                            (band_high, top, OBJECT_BODY_BGR)])
    _draw_cap(frame, axis_xy, radius, top, OBJECT_CAP_BGR)


def _draw_quad(frame: _Frame, corner: np.ndarray, edge_a: np.ndarray, edge_b: np.ndarray, colour) -> None:
    """A flat parallelogram (corner + s edge_a + r edge_b, s, r in [0, 1)), ray-cast per pixel like
    the cylinders: a pixel is the face's when its centre's ray hits inside it (``fillPoly`` also
    takes the boundary pixels: a box's band came out 7 % larger than its model, ray-cast 4 %)."""
    quad = np.array([corner, corner + edge_a, corner + edge_a + edge_b, corner + edge_b])
    normal = np.cross(edge_a, edge_b)
    normal = normal / np.linalg.norm(normal)
    centre = quad.mean(axis=0)
    if normal @ (frame.eye - centre) <= 0.0:
        normal = -normal
    projected = frame.project_bbox(quad)
    if projected is None:
        return
    region, _ = projected
    t = frame.plane_depth(region, centre, normal)
    with np.errstate(invalid="ignore"):
        hit = frame.eye + np.where(np.isfinite(t), t, 0.0)[..., None] * frame.world_rays(region)
        rel = hit - corner
        sa = rel @ edge_a / float(edge_a @ edge_a)
        sb = rel @ edge_b / float(edge_b @ edge_b)
    inside = np.isfinite(t) & (sa >= 0.0) & (sa < 1.0) & (sb >= 0.0) & (sb < 1.0)
    frame.draw(region, inside, t, _shade(colour, normal))


def _draw_box_object(frame: _Frame, base: np.ndarray, size, yaw: float, height: float, marker: float | None = None) -> None:
    """A box object (shape "box"): its visible sides, each split into body, green band and body,
    and its top in the cap colour."""
    c, s = math.cos(yaw), math.sin(yaw)
    hx, hy = float(size[0]) / 2.0, float(size[1]) / 2.0
    corners = np.array([[hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy]]) @ np.array([[c, -s], [s, c]]).T + base[:2]
    centre_z = marker_centre(base, height, marker)[2]
    top = base[2] + height
    band_low = max(centre_z - MARKER_BAND_HEIGHT / 2.0, base[2])
    band_high = min(centre_z + MARKER_BAND_HEIGHT / 2.0, top)
    middle = np.array([base[0], base[1], top - height / 2.0])
    if frame.eye[2] > top:
        a = np.array([*corners[2], top])
        _draw_quad(frame, a, np.array([*(corners[3] - corners[2]), 0.0]), np.array([*(corners[1] - corners[2]), 0.0]),
                   OBJECT_CAP_BGR)
    for i in range(4):
        a, b = corners[i], corners[(i + 1) % 4]
        out = np.array([*((a + b) / 2.0 - middle[:2]), 0.0])
        if out @ (frame.eye - np.array([*((a + b) / 2.0), middle[2]])) <= 0.0:
            continue  # back face
        for z0, z1, colour in ((base[2], band_low, OBJECT_BODY_BGR), (band_low, band_high, MARKER_BGR),
                               (band_high, top, OBJECT_BODY_BGR)):
            if z1 > z0:
                _draw_quad(frame, np.array([*a, z0]), np.array([*(b - a), 0.0]), np.array([0.0, 0.0, z1 - z0]), colour)


def render_camera(
    scenario,
    object_positions: dict[str, np.ndarray],
    T_world_camera: np.ndarray,
    rng: np.random.Generator | None = None,
    *,
    brightness: float = 1.0,
    model: CameraModel | None = None,
    object_yaws: dict[str, float] | None = None,
) -> np.ndarray:
    """Render the wrist camera image (H, W, 3) uint8 BGR of a scenario.

    Args:
        scenario: a ``shared.scenario.Scenario`` (walls, obstacles, objects are drawn).
        object_positions: current base position (3,) [m] of each graspable object by name; an
            object missing here is drawn at its scenario position.
        T_world_camera: camera pose (4, 4) in the world.
        rng: generator for the pixel noise; None renders without noise (a clean image).
        brightness: scene illumination factor (1.0 nominal) applied before the noise.
        model: intrinsics and image size; default ``shared.robot.camera_matrix()``, 320 x 240.
        object_yaws: current yaw [rad] of each box object by name (it turns with the tool while
            held); missing: its scenario yaw.
    """
    frame = _Frame(model or _default_model(), T_world_camera)
    _draw_background(frame, scenario.walls)
    for obstacle in scenario.obstacles:
        if obstacle.shape == "box":
            _draw_box(frame, obstacle)
        elif _horizontal_distance(frame, obstacle.center) > obstacle.radius:
            centre = np.asarray(obstacle.center, dtype=float)
            _draw_cylinder(frame, centre, obstacle.radius, [(0.0, obstacle.height, PILLAR_BGR)])
            _draw_cap(frame, centre, obstacle.radius, obstacle.height, PILLAR_BGR)
    for obj in scenario.objects:
        base = np.asarray(object_positions.get(obj.name, obj.position), dtype=float)
        if obj.shape == "box":
            yaw = (object_yaws or {}).get(obj.name, obj.yaw)
            _draw_box_object(frame, base, obj.size, float(yaw), float(obj.height), obj.grasp_height)
        else:
            _draw_object(frame, base, float(obj.radius), float(obj.height), obj.grasp_height)
    image = frame.image
    if brightness != 1.0:
        image *= np.float32(brightness)
    if BLUR_SIGMA > 0.0:
        image = cv2.GaussianBlur(image, (0, 0), BLUR_SIGMA)  # type: ignore[assignment]
    if rng is not None:
        image += _noise(rng, image.shape)
    np.clip(image + np.float32(0.5), 0.0, 255.0, out=image)
    return image.astype(np.uint8)


_NOISE_POOL: np.ndarray | None = None
_NOISE_POOL_SEED = 20071  # fixed: the pool is a constant; the caller's rng picks the window


def _noise(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    """Gaussian pixel noise (shape) of NOISE_SIGMA grey levels, drawn with the caller's rng.

    Drawing 230 k normals per frame costs ~5 ms; instead a fixed pool of four frames' worth
    is made once and each frame takes a window at an rng-chosen offset (same rng state, same
    noise), so the noise is still seeded and varies frame to frame.
    """
    global _NOISE_POOL
    size = int(np.prod(shape))
    if _NOISE_POOL is None or _NOISE_POOL.size < 4 * size:
        pool_rng = np.random.default_rng(_NOISE_POOL_SEED)
        _NOISE_POOL = pool_rng.standard_normal(4 * size, dtype=np.float32) * np.float32(NOISE_SIGMA)
    start = int(rng.integers(0, _NOISE_POOL.size - size + 1))
    return _NOISE_POOL[start : start + size].reshape(shape)
