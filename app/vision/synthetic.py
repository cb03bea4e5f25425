"""Synthetic RGB-D cameras looking at the task table, for running the workspace scan in sim.

Each view is ray-cast per pixel rather than rasterised: the table plane (with the chessboard
and the target discs) is shaded analytically with an anti-aliased edge ramp, and the cubes
are intersected as boxes with 4x4 supersampling inside their small image footprint. That
keeps the edges sub-pixel accurate, which is what the calibration and the blob centroids
measure, and gives an exact z-buffer for the depth image. Then the camera effects: gain,
offset, a lighting gradient, a slight white-balance shift, optical blur and sensor noise,
all drawn from ``seed`` so the same seed gives the same images.

Frames as in :mod:`app.core.scene` (base frame, z down, metres). Camera frames follow
OpenCV: x right, y down, z along the optical axis.
"""

from __future__ import annotations

from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from app.core.scene import Scene
from app.vision.camera_file import (
    CameraFile,
    Intrinsics,
    ObjectSpec,
    dumps_compact,
    hsv_ranges_for_colors,
    save_camera_file,
)
from app.vision.geometry import UNDISTORT_CRITERIA, invert_rigid, project

F32 = NDArray[np.float32]
F64 = NDArray[np.float64]

DEFAULT_INTRINSICS = Intrinsics(fx=900.0, fy=900.0, cx=640.0, cy=360.0)
_LIGHT_DIR = np.array([0.35, 0.25, -1.0]) / np.linalg.norm([0.35, 0.25, -1.0])  # towards light
_TABLE_HALF = (0.60, 0.45)  # table extent around the origin, m
_FLOOR_DROP = 0.75  # floor below the table, m
_TABLE_BGR = np.array([160.0, 170.0, 176.0])
_FLOOR_BGR = np.array([55.0, 55.0, 60.0])
_BOARD_BLACK, _BOARD_WHITE = 28.0, 228.0


def _shade(normal: ArrayLike) -> float:
    """Lambert shading with a strong ambient term, so side faces stay well exposed."""
    return 0.5 + 0.5 * max(0.0, float(np.dot(np.asarray(normal, dtype=np.float64), _LIGHT_DIR)))


def _bgr(color: str) -> F64:
    return np.array([int(color[i : i + 2], 16) for i in (5, 3, 1)], dtype=np.float64)


@dataclass(frozen=True)
class SimCamera:
    """A simulated camera: pose in the base frame (OpenCV camera axes) and intrinsics."""

    name: str
    base_T_cam: F64
    intrinsics: Intrinsics = DEFAULT_INTRINSICS
    width: int = 1280
    height: int = 720

    def project(self, points_base: ArrayLike) -> F64:
        """Pixel coordinates of base-frame points."""
        return project(invert_rigid(self.base_T_cam), points_base, self.intrinsics)


def look_at(eye: ArrayLike, target: ArrayLike) -> F64:
    """Camera pose at ``eye`` looking at ``target``, image "down" towards gravity (+z)."""
    e = np.asarray(eye, dtype=np.float64)
    z = np.asarray(target, dtype=np.float64) - e
    z /= np.linalg.norm(z)
    x = np.cross([0.0, 0.0, 1.0], z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    out = np.eye(4)
    out[:3, :3] = np.stack([x, y, z], axis=1)
    out[:3, 3] = e
    return out


def default_rig(
    *,
    table_z: float = 0.70,
    radius_m: float = 0.55,
    height_m: float = 0.55,
    count: int = 4,
    intrinsics: Intrinsics = DEFAULT_INTRINSICS,
) -> list[SimCamera]:
    """Cameras spaced evenly around the table (first at 45°), aimed at its centre."""
    cams = []
    for k in range(count):
        a = np.radians(45.0 + 360.0 * k / count)
        eye = (radius_m * np.cos(a), radius_m * np.sin(a), table_z - height_m)
        pose = look_at(eye, (0.0, 0.0, table_z))
        cams.append(SimCamera(name=f"cam_{k + 1}", base_T_cam=pose, intrinsics=intrinsics))
    return cams


@dataclass(frozen=True)
class SimBoard:
    """The printed chessboard lying on the table, axes aligned with the base frame.

    Default: 9x6 inner corners of 20 mm (10x7 squares, 0.20 x 0.14 m) on paper with a 12 mm
    white margin, centred on the table. A 25 mm board would reach to 1.75 cm of the default
    cubes, close enough for a cube to hide its edge from a low camera; 20 mm leaves room.
    """

    inner_corners: tuple[int, int] = (9, 6)
    square_m: float = 0.020
    margin_m: float = 0.012
    center_xy: tuple[float, float] = (0.0, 0.0)

    def origin_xy(self) -> tuple[float, float]:
        """Base-frame xy of the first inner corner (the board frame's origin)."""
        w, h = self.inner_corners
        return (
            self.center_xy[0] - 0.5 * (w - 1) * self.square_m,
            self.center_xy[1] - 0.5 * (h - 1) * self.square_m,
        )

    def paper_half_extent(self) -> tuple[float, float]:
        w, h = self.inner_corners
        return (
            0.5 * (w + 1) * self.square_m + self.margin_m,
            0.5 * (h + 1) * self.square_m + self.margin_m,
        )

    def base_T_board(self, table_z: float) -> F64:
        out = np.eye(4)
        out[:2, 3] = self.origin_xy()
        out[2, 3] = table_z
        return out


@dataclass(frozen=True)
class Lighting:
    """Photometric effects: ``gain``/``offset`` on intensities, a linear ``gradient`` of the
    gain (fraction per half image, x then y), per-channel ``white_balance`` (B, G, R), optical
    ``blur_sigma`` (px) and sensor noise; depth noise in mm (plus a little per metre²)."""

    gain: float = 1.0
    offset: float = 0.0
    gradient: tuple[float, float] = (0.0, 0.0)
    white_balance: tuple[float, float, float] = (1.0, 1.0, 1.0)
    blur_sigma: float = 0.8
    noise_sigma: float = 2.0
    depth_noise_mm: float = 1.0
    depth_dropout: float = 0.003


def random_lighting(rng: np.random.Generator) -> Lighting:
    """Mild random lighting, as varies between cameras and sessions."""
    wb = rng.uniform(0.97, 1.03, size=3)
    return Lighting(
        gain=float(rng.uniform(0.85, 1.15)),
        offset=float(rng.uniform(-8.0, 8.0)),
        gradient=(float(rng.uniform(-0.15, 0.15)), float(rng.uniform(-0.15, 0.15))),
        white_balance=(float(wb[0]), float(wb[1]), float(wb[2])),
        blur_sigma=float(rng.uniform(0.6, 1.0)),
        noise_sigma=float(rng.uniform(1.5, 3.0)),
    )


@dataclass(frozen=True)
class RenderedView:
    """One simulated camera's output and the camera file that describes it."""

    camera: SimCamera
    image: NDArray[np.uint8]  # BGR
    depth_mm: NDArray[np.uint16]  # z-depth along the optical axis, 0 = no reading
    camera_file: CameraFile
    lighting: Lighting = field(default_factory=Lighting)

    def image_png(self) -> bytes:
        return _png(self.image)

    def depth_png(self) -> bytes:
        return _png(self.depth_mm)


def _png(img: NDArray[np.uint8] | NDArray[np.uint16]) -> bytes:
    ok, buf = cv2.imencode(".png", img)
    if not ok:  # pragma: no cover - OpenCV always encodes these
        raise RuntimeError("PNG encoding failed")
    return bytes(buf.tobytes())


def camera_file_for(
    scene: Scene, camera: SimCamera, *, board: SimBoard | None = None
) -> CameraFile:
    """The camera file a user would write for this camera: intrinsics, board, colours."""
    board = board or SimBoard()
    ranges = hsv_ranges_for_colors({o.name: o.color for o in (*scene.items, *scene.targets)})
    objects: dict[str, ObjectSpec] = {}
    for o in scene.items:
        lo, hi = ranges[o.name]
        objects[o.name] = ObjectSpec(hsv_low=lo, hsv_high=hi, height_m=scene.cube_size, shape="box")
    for o in scene.targets:
        lo, hi = ranges[o.name]
        objects[o.name] = ObjectSpec(
            hsv_low=lo, hsv_high=hi, height_m=0.0, shape="disc", footprint_m=2 * scene.target_radius
        )
    return CameraFile.model_validate(
        {
            "name": camera.name,
            "image_size": (camera.width, camera.height),
            "intrinsics": camera.intrinsics,
            "board": {
                "inner_corners": board.inner_corners,
                "square_m": board.square_m,
                "base_T_board": board.base_T_board(scene.table_z).tolist(),
            },
            "objects": objects,
        }
    )


# --------------------------------------------------------------------------------------
# Rendering
# --------------------------------------------------------------------------------------


def _coverage(f: F32) -> F32:
    """Box-filtered coverage of the region ``f > 0`` (f smooth), from f's pixel gradient."""
    gr, gc = np.gradient(f)
    width = np.abs(gr) + np.abs(gc) + np.float32(1e-9)
    out: F32 = np.clip(0.5 + f / width, 0.0, 1.0).astype(np.float32)
    return out


def _crop(camera: SimCamera, points_base: F64, margin: int = 3) -> tuple[slice, slice] | None:
    px = camera.project(points_base)
    if not np.all(np.isfinite(px)):
        return None
    c0 = max(int(np.floor(px[:, 0].min())) - margin, 0)
    c1 = min(int(np.ceil(px[:, 0].max())) + margin + 1, camera.width)
    r0 = max(int(np.floor(px[:, 1].min())) - margin, 0)
    r1 = min(int(np.ceil(px[:, 1].max())) + margin + 1, camera.height)
    if c1 - c0 < 2 or r1 - r0 < 2:
        return None
    return slice(r0, r1), slice(c0, c1)


def _pixel_rays(k: Intrinsics, us: ArrayLike, vs: ArrayLike) -> tuple[F32, F32]:
    """Normalised ray coordinates x', y' for the pixel grid ``us`` x ``vs`` (columns, rows),
    broadcastable to (len(vs), len(us)); through the lens distortion if there is any."""
    u = np.asarray(us, dtype=np.float64)
    v = np.asarray(vs, dtype=np.float64)
    if not any(k.dist):
        return (
            ((u - k.cx) / k.fx).astype(np.float32)[None, :],
            ((v - k.cy) / k.fy).astype(np.float32)[:, None],
        )
    grid = np.stack(np.meshgrid(u, v), axis=-1).reshape(-1, 1, 2)
    und = cv2.undistortPoints(grid, k.matrix(), k.dist_array(), criteria=UNDISTORT_CRITERIA)
    xy = np.asarray(und, dtype=np.float32).reshape(len(v), len(u), 2)
    return xy[..., 0], xy[..., 1]


class _Canvas:
    """Per-pixel rays of one camera and the colour/depth buffers being drawn into."""

    def __init__(self, camera: SimCamera) -> None:
        k = camera.intrinsics
        self.camera = camera
        self.rot = camera.base_T_cam[:3, :3]
        self.eye = camera.base_T_cam[:3, 3]
        xs, ys = _pixel_rays(k, np.arange(camera.width), np.arange(camera.height))
        r = self.rot.astype(np.float32)
        self.d = [r[i, 0] * xs + r[i, 1] * ys + r[i, 2] for i in range(3)]
        self.color = np.zeros((camera.height, camera.width, 3), dtype=np.float32)
        self.depth = np.full((camera.height, camera.width), np.inf, dtype=np.float32)

    def plane_hit(self, z: float, rows: slice, cols: slice) -> tuple[F32, F32, F32]:
        """Base-frame x, y and the ray parameter (= z-depth) where pixels meet ``z``."""
        dz = self.d[2][rows, cols]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (np.float32(z) - np.float32(self.eye[2])) / dz
        t = np.where(t > 0, t, np.inf).astype(np.float32)
        x = (np.float32(self.eye[0]) + t * self.d[0][rows, cols]).astype(np.float32)
        y = (np.float32(self.eye[1]) + t * self.d[1][rows, cols]).astype(np.float32)
        return x, y, t


def _draw_table(cv: _Canvas, scene: Scene) -> None:
    full = (slice(None), slice(None))
    x, y, t = cv.plane_hit(scene.table_z, *full)
    on_table = (np.abs(x) < _TABLE_HALF[0]) & (np.abs(y) < _TABLE_HALF[1]) & np.isfinite(t)
    tex = (
        1.0
        + 0.03 * np.sin(2 * np.pi * x / 0.21 + 1.3) * np.sin(2 * np.pi * y / 0.17)
        + 0.015 * np.sin(2 * np.pi * (9.0 * x + 0.5 * np.sin(13.0 * y)))
    ).astype(np.float32)
    top = np.float32(_shade((0.0, 0.0, -1.0)))
    table = (tex * top)[..., None] * _TABLE_BGR.astype(np.float32)
    _, _, tf = cv.plane_hit(scene.table_z + _FLOOR_DROP, *full)
    floor = np.broadcast_to((_FLOOR_BGR * top).astype(np.float32), table.shape)
    cv.color[:] = np.where(on_table[..., None], table, floor)
    cv.depth[:] = np.where(on_table, t, tf)


def _draw_board(cv: _Canvas, scene: Scene, board: SimBoard) -> None:
    hx, hy = board.paper_half_extent()
    cx, cy = board.center_xy
    corners = np.array(
        [[cx + sx * hx, cy + sy * hy, scene.table_z] for sx in (-1, 1) for sy in (-1, 1)]
    )
    crop = _crop(cv.camera, corners)
    if crop is None:
        return
    x, y, _ = cv.plane_hit(scene.table_z, *crop)
    ox, oy = board.origin_xy()
    u = (x - np.float32(ox)) / np.float32(board.square_m)
    v = (y - np.float32(oy)) / np.float32(board.square_m)
    w, h = board.inner_corners
    m = board.margin_m / board.square_m

    def smooth_sign(a: F32) -> F32:
        # +1 in even cells, -1 in odd ones, with an anti-aliased ramp across cell borders.
        parity = np.where(np.floor(a).astype(np.int64) % 2 == 0, 1.0, -1.0).astype(np.float32)
        return (2.0 * _coverage(parity * np.abs(a - np.round(a)).astype(np.float32)) - 1.0).astype(
            np.float32
        )

    checker = 0.5 * (_BOARD_BLACK + _BOARD_WHITE) - 0.5 * (_BOARD_WHITE - _BOARD_BLACK) * (
        smooth_sign(u) * smooth_sign(v)
    )
    inside = _coverage(np.minimum(u + 1, w - u)) * _coverage(np.minimum(v + 1, h - v))
    paper = _coverage(np.minimum(u + 1 + m, w + m - u)) * _coverage(
        np.minimum(v + 1 + m, h + m - v)
    )
    top = np.float32(_shade((0.0, 0.0, -1.0)))
    grey = (_BOARD_WHITE * (1 - inside) + checker * inside) * top
    region = cv.color[crop]
    region[:] = region * (1 - paper)[..., None] + (grey * paper)[..., None]


def _draw_disc(
    cv: _Canvas, scene: Scene, xy: tuple[float, float], radius: float, color: str
) -> None:
    r = radius
    pts = np.array(
        [[xy[0] + sx * r, xy[1] + sy * r, scene.table_z] for sx in (-1, 1) for sy in (-1, 1)]
    )
    crop = _crop(cv.camera, pts)
    if crop is None:
        return
    x, y, _ = cv.plane_hit(scene.table_z, *crop)
    cover = _coverage(np.float32(r) - np.hypot(x - np.float32(xy[0]), y - np.float32(xy[1])))
    col = (_bgr(color) * _shade((0.0, 0.0, -1.0))).astype(np.float32)
    region = cv.color[crop]
    region[:] = region * (1 - cover)[..., None] + col * cover[..., None]


def _draw_box(
    cv: _Canvas, center: F64, half: float, yaw: float, color: str, *, supersample: int = 4
) -> None:
    """Ray-cast an upright box (slab test) with ``supersample``² rays per pixel."""
    c, s = np.cos(yaw), np.sin(yaw)
    rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    offs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * half
    crop = _crop(cv.camera, center + offs @ rz.T)
    if crop is None:
        return
    rows, cols = crop
    k = cv.camera.intrinsics
    n = supersample
    sub = (np.arange(n) + 0.5) / n - 0.5
    uu = (np.arange(cols.start, cols.stop)[:, None] + sub[None, :]).ravel()
    vv = (np.arange(rows.start, rows.stop)[:, None] + sub[None, :]).ravel()
    xs, ys = _pixel_rays(k, uu, vv)
    # ray directions in the box frame, shape (H*n, W*n, 3); o + t d with t = z-depth
    d_cam = np.stack(np.broadcast_arrays(xs, ys, np.ones((1, 1))), axis=-1).astype(np.float64)
    rot = rz.T @ cv.rot
    d = d_cam @ rot.T
    o = rz.T @ (cv.eye - center)
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (-half - o) / d
        t2 = (half - o) / d
    t_near = np.minimum(t1, t2)
    t_far = np.maximum(t1, t2)
    t_in = np.nanmax(t_near, axis=-1)
    t_out = np.nanmin(t_far, axis=-1)
    hit = (t_out >= t_in) & (t_in > 0)
    axis = np.nanargmax(t_near, axis=-1)
    sign = -np.sign(np.take_along_axis(d, axis[..., None], axis=-1)[..., 0])
    base = _bgr(color)
    face_col = np.zeros((3, 2, 3))
    for ax in range(3):
        for j, sg in enumerate((-1.0, 1.0)):
            normal = np.zeros(3)
            normal[ax] = sg
            face_col[ax, j] = base * _shade(rz @ normal)
    col = face_col[axis, (sign > 0).astype(np.int64)]
    hh, ww = rows.stop - rows.start, cols.stop - cols.start
    hit_f = hit.reshape(hh, n, ww, n).astype(np.float32)
    cover = hit_f.mean(axis=(1, 3))
    col_sum = (col * hit[..., None]).reshape(hh, n, ww, n, 3).sum(axis=(1, 3))
    with np.errstate(divide="ignore", invalid="ignore"):
        mean_col = np.where(
            cover[..., None] > 0, col_sum / (hit_f.sum(axis=(1, 3))[..., None]), 0.0
        )
    region = cv.color[crop]
    region[:] = region * (1 - cover)[..., None] + mean_col * cover[..., None]
    # depth from the ray through each pixel centre (sub-sample nearest to it)
    mid = n // 2
    t_c = np.where(hit, t_in, np.inf).reshape(hh, n, ww, n)[:, mid, :, mid]
    cv.depth[crop] = np.minimum(cv.depth[crop], t_c.astype(np.float32))


def _gaussian_noise(rng: np.random.Generator, shape: tuple[int, ...], sigma: float) -> F32:
    """Gaussian noise from OpenCV's generator (several times faster than numpy's for a
    full frame), seeded from ``rng`` right before use so it stays deterministic."""
    out = np.empty(shape, dtype=np.float32)
    cv2.setRNGSeed(int(rng.integers(1, 2**31)))
    ch = shape[2] if len(shape) == 3 else 1
    cv2.randn(out, np.zeros(ch), np.full(ch, float(sigma)))
    return out


def _apply_camera(
    cv: _Canvas, lighting: Lighting, rng: np.random.Generator
) -> tuple[NDArray[np.uint8], NDArray[np.uint16]]:
    cam = cv.camera
    img = cv.color
    if lighting.blur_sigma > 0:
        img = np.asarray(cv2.GaussianBlur(img, (0, 0), lighting.blur_sigma), dtype=np.float32)
    gx = (np.arange(cam.width, dtype=np.float32) - cam.width / 2) / (cam.width / 2)
    gy = (np.arange(cam.height, dtype=np.float32) - cam.height / 2) / (cam.height / 2)
    gain = np.float32(lighting.gain) * (
        1
        + np.float32(lighting.gradient[0]) * gx[None, :]
        + np.float32(lighting.gradient[1]) * gy[:, None]
    )
    wb = np.asarray(lighting.white_balance, dtype=np.float32)
    img *= gain[..., None] * wb
    img += np.float32(lighting.offset)
    img += _gaussian_noise(rng, img.shape, lighting.noise_sigma)
    np.clip(img, 0, 255, out=img)
    image = np.rint(img).astype(np.uint8)

    z = cv.depth
    finite = np.isfinite(z) & (z < 6.0)
    z_mm = np.where(finite, z, 0).astype(np.float32) * np.float32(1000.0)
    sigma_mm = np.float32(lighting.depth_noise_mm) * (1 + np.float32(0.5) * z_mm * z_mm * 1e-6)
    z_mm += _gaussian_noise(rng, z.shape, 1.0) * sigma_mm
    dropout = rng.random(size=z.shape, dtype=np.float32) < lighting.depth_dropout
    np.clip(np.rint(z_mm), 1, 65535, out=z_mm)
    depth = np.where(finite & ~dropout, z_mm, 0).astype(np.uint16)
    return image, depth


def render_view(
    scene: Scene,
    camera: SimCamera,
    *,
    seed: int = 0,
    lighting: Lighting | None = None,
    board: SimBoard | None = None,
    board_visible: bool = True,
    hidden: Collection[str] = (),
    yaws: Mapping[str, float] | None = None,
) -> RenderedView:
    """Render one camera's colour and aligned depth image of the scene.

    Args:
        seed: drives the random lighting (when ``lighting`` is None) and all noise.
        lighting: fixed photometric settings instead of random mild ones.
        board_visible: False covers the chessboard (to exercise "board not found").
        hidden: names of items/targets left out of the picture (the camera file keeps them).
        yaws: rotation of cubes about the vertical, radians, by name (default 0).
    """
    board = board or SimBoard()
    rng = np.random.default_rng(seed)
    light = lighting if lighting is not None else random_lighting(rng)
    cv = _Canvas(camera)
    _draw_table(cv, scene)
    if board_visible:
        _draw_board(cv, scene, board)
    for tgt in scene.targets:
        if tgt.name not in hidden:
            _draw_disc(cv, scene, tgt.xy, scene.target_radius, tgt.color)
    eye = camera.base_T_cam[:3, 3]
    cubes = [(i, o) for i, o in enumerate(scene.items) if o.name not in hidden]
    cubes.sort(key=lambda io: -float(np.linalg.norm(np.asarray(scene.item_center(io[0])) - eye)))
    for i, o in cubes:  # far to near, so nearer cubes are blended over farther ones
        yaw = (yaws or {}).get(o.name, 0.0)
        _draw_box(cv, np.asarray(scene.item_center(i)), 0.5 * scene.cube_size, yaw, o.color)
    image, depth = _apply_camera(cv, light, rng)
    return RenderedView(
        camera=camera,
        image=image,
        depth_mm=depth,
        camera_file=camera_file_for(scene, camera, board=board),
        lighting=light,
    )


def render_rig(
    scene: Scene,
    *,
    seed: int = 0,
    cameras: Sequence[SimCamera] | None = None,
    lighting: Lighting | None = None,
    board: SimBoard | None = None,
    hidden: Collection[str] = (),
    yaws: Mapping[str, float] | None = None,
) -> list[RenderedView]:
    """Render every camera of the rig (default: :func:`default_rig`), each its own seed."""
    cams = list(cameras) if cameras is not None else default_rig(table_z=scene.table_z)
    seeds = np.random.SeedSequence(seed).generate_state(len(cams))
    return [
        render_view(
            scene, cam, seed=int(s), lighting=lighting, board=board, hidden=hidden, yaws=yaws
        )
        for cam, s in zip(cams, seeds, strict=True)
    ]


def write_sim_dataset(
    scene: Scene, outdir: str | Path, *, seed: int = 0
) -> list[tuple[Path, Path, Path]]:
    """Write ``cam_N.json``, ``cam_N.png`` and ``cam_N_depth.png`` per camera, plus the true
    layout as ``scene.json``; returns the (camera file, image, depth) paths per camera."""
    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for view in render_rig(scene, seed=seed):
        stem = view.camera.name
        cam_path, img_path, depth_path = (
            out / f"{stem}.json",
            out / f"{stem}.png",
            out / f"{stem}_depth.png",
        )
        save_camera_file(view.camera_file, cam_path)
        img_path.write_bytes(view.image_png())
        depth_path.write_bytes(view.depth_png())
        paths.append((cam_path, img_path, depth_path))
    (out / "scene.json").write_text(dumps_compact(scene.model_dump(mode="json")) + "\n")
    return paths


# --------------------------------------------------------------------------------------
# Live pictures (the simulator's camera video, app/video)
# --------------------------------------------------------------------------------------

BODY_RADIUS_M = 0.011  # the everted body, as the 3D view draws it
TIP_RADIUS_M = 0.018  # the gripper at its tip
_BODY_BGR = np.array([225.0, 235.0, 235.0])
_TIP_BGR = {False: np.array([100.0, 90.0, 90.0]), True: np.array([120.0, 200.0, 40.0])}


def scaled(camera: SimCamera, width: int, height: int) -> SimCamera:
    """The same camera at another resolution (intrinsics scaled to it)."""
    sx, sy = width / camera.width, height / camera.height
    k = camera.intrinsics
    return SimCamera(
        name=camera.name,
        base_T_cam=camera.base_T_cam,
        intrinsics=Intrinsics(fx=k.fx * sx, fy=k.fy * sy, cx=k.cx * sx, cy=k.cy * sy, dist=k.dist),
        width=width,
        height=height,
    )


def _body_crop(camera: SimCamera, a: F64, b: F64, r: float) -> tuple[slice, slice]:
    """Pixels a capsule from ``a`` to ``b`` can cover; the whole picture when part of it is
    behind the camera (a projection would fold it over)."""
    offs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * r
    pts = np.concatenate([a + offs, b + offs])
    cam_T_base = invert_rigid(camera.base_T_cam)
    z = pts @ cam_T_base[:3, :3].T[:, 2] + cam_T_base[2, 3]
    if np.all(z > 1e-3):
        crop = _crop(camera, pts)
        if crop is None:
            return slice(0, 0), slice(0, 0)
        return crop
    return slice(0, camera.height), slice(0, camera.width)


def _draw_capsule(cv: _Canvas, a: F64, b: F64, r: float, bgr: F64) -> None:
    """Ray-cast a cylinder from ``a`` to ``b`` (radius ``r``), depth-tested against what is
    drawn; lit as the cubes are."""
    rows, cols = _body_crop(cv.camera, a, b, r)
    if rows.stop - rows.start < 1 or cols.stop - cols.start < 1:
        return
    axis = b - a
    length = float(np.linalg.norm(axis))
    if length < 1e-6:
        return
    u = (axis / length).astype(np.float32)
    d = [cv.d[i][rows, cols] for i in range(3)]
    w = (cv.eye - a).astype(np.float32)
    du = d[0] * u[0] + d[1] * u[1] + d[2] * u[2]
    wu = float(w @ u)
    dd = [d[i] - du * u[i] for i in range(3)]
    ww = w - wu * u
    qa = dd[0] * dd[0] + dd[1] * dd[1] + dd[2] * dd[2]
    qb = 2.0 * (dd[0] * ww[0] + dd[1] * ww[1] + dd[2] * ww[2])
    qc = np.float32(ww @ ww - r * r)
    disc = qb * qb - 4.0 * qa * qc
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (-qb - np.sqrt(np.maximum(disc, 0.0))) / (2.0 * qa)
    s = wu + t * du
    depth = cv.depth[rows, cols]
    hit = (disc > 0) & (t > 0) & (s >= 0) & (s <= length) & (t < depth)
    if not hit.any():
        return
    normal = [(w[i] + t * d[i] - s * u[i]) / np.float32(r) for i in range(3)]
    lit = normal[0] * _LIGHT_DIR[0] + normal[1] * _LIGHT_DIR[1] + normal[2] * _LIGHT_DIR[2]
    shade = (0.5 + 0.5 * np.maximum(lit, 0.0)).astype(np.float32)
    region = cv.color[rows, cols]
    region[hit] = shade[hit][:, None] * bgr.astype(np.float32)
    depth[hit] = t[hit]


class LiveRenderer:
    """One camera's picture of the scene as it moves, cheap enough for live video.

    What does not move (the table, the chessboard, the targets) is drawn once per scene; each
    picture copies it and ray-casts only the cubes and the robot's body (a straight tube from
    the base to the tip, as the 3D view draws it) into their own small crops. No blur or
    noise: the picture goes through a video encoder, which would spend its bits on noise.
    Pictures are RGB (the video's order), not the BGR of :func:`render_view`.
    """

    def __init__(self, scene: Scene, camera: SimCamera, *, board: SimBoard | None = None) -> None:
        self.scene = scene
        self.camera = camera
        self._cv = _Canvas(camera)
        _draw_table(self._cv, scene)
        _draw_board(self._cv, scene, board or SimBoard())
        for tgt in scene.targets:
            _draw_disc(self._cv, scene, tgt.xy, scene.target_radius, tgt.color)
        self._color = self._cv.color.copy()
        self._depth = self._cv.depth.copy()
        self._out = np.empty((camera.height, camera.width, 3), dtype=np.uint8)

    def render(
        self, *, tip: Sequence[float], items: Sequence[Sequence[float]], gripper: bool
    ) -> NDArray[np.uint8]:
        """The picture with the cubes at ``items`` (centres) and the tip at ``tip`` (a new
        array each call: a sink may keep it)."""
        cv = self._cv
        np.copyto(cv.color, self._color)
        np.copyto(cv.depth, self._depth)
        eye = self.camera.base_T_cam[:3, 3]
        cubes = [
            (np.asarray(p, dtype=np.float64), o.color)
            for p, o in zip(items, self.scene.items, strict=False)
            if all(np.isfinite(v) for v in p)
        ]
        cubes.sort(key=lambda pc: -float(np.linalg.norm(pc[0] - eye)))
        for centre, color in cubes:
            _draw_box(cv, centre, 0.5 * self.scene.cube_size, 0.0, color, supersample=2)
        tip_v = np.asarray(tip, dtype=np.float64)
        if np.all(np.isfinite(tip_v)):
            _draw_capsule(cv, np.zeros(3), tip_v, BODY_RADIUS_M, _BODY_BGR)
            # the gripper: a short fat capsule at the tip, which reads as a ball
            _draw_capsule(
                cv, tip_v - (0.0, 0.0, 0.004), tip_v, TIP_RADIUS_M, _TIP_BGR[bool(gripper)]
            )
        # every shade is at most 1 and every colour at most 255: no clipping needed
        np.copyto(self._out, cv.color[..., ::-1], casting="unsafe")
        return self._out.copy()
