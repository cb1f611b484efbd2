"""The simulator's renderer: what each camera of the scanner sees, from a triangle mesh.

The renderer is the only part of the simulator that reads the mesh.  It makes 8-bit images
the way the real cameras would: perspective with OpenCV lens distortion, a laser sheet of
finite (Gaussian) thickness lighting the surface, Lambertian shading, an ambient-light
background, a reflection of the stripe, stray light, specular glints, and sensor noise; and
chessboard images (on a calibration rig or held in front of a camera) for calibration.

A z-buffer rasteriser written in numpy, because no installed library renders a mesh
offscreen headless: only the triangles whose screen box touches the lit band are
rasterised, then each band pixel's ray is intersected exactly with its visible triangle,
so the stripe's position is exact to float precision, not to the triangle raster.
"""
from dataclasses import dataclass

import numpy as np

from ..blas import small_problems
from .config import nominal_camera_pose, nominal_intrinsics, nominal_laser_origin
from .triangulation import CameraModel


def _rotation(rng, deg):
    """A small random rotation (axis uniform, angle ~ N(0, deg))."""
    import cv2
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    return cv2.Rodrigues(axis * np.radians(rng.normal(0.0, deg)))[0]


@dataclass
class SimCamera:
    camera: CameraModel
    R0: np.ndarray            # camera -> world rotation (columns: camera axes)
    C0: np.ndarray            # camera centre in the world with the stage at 0
    unit: int                 # the unit (laser) it belongs to


@dataclass
class SimLaser:
    n: np.ndarray             # the sheet's unit normal (world)
    p0: np.ndarray            # fan origin in the world with the stage at 0


class SimHardware:
    """The simulated scanner as built: the design of the config plus seeded build errors.

    Only the renderer and the virtual controller see this; the pipeline has the config and
    whatever calibration recovers from the images.
    """

    def __init__(self, cfg, seed=None):
        sim = cfg["simulator"]
        self.cfg = cfg
        seed = int(sim["seed"] if seed is None else seed)
        K0, dist0, size = nominal_intrinsics(cfg)
        origin = np.asarray(sim["stage_origin_mm"], float)
        d = np.asarray(sim["stage_direction"], float)
        self.axis = d / np.linalg.norm(d)
        self.sigma_mm = float(sim["stripe_sigma_mm"])
        self.cameras, self.lasers = [], []
        # each laser's and each camera's errors from its own stream: a unit keeps its errors
        # whatever the number of units or cameras
        for u in cfg["units"]:
            rng = np.random.default_rng([seed, 1000 + int(u["index"])])
            n = _rotation(rng, sim["laser_tilt_error_deg"]) @ np.array([1.0, 0, 0])
            L = nominal_laser_origin(cfg, u, 0.0) + origin + n * rng.normal(0, sim["laser_offset_error_mm"])
            self.lasers.append(SimLaser(n, L))
        for c in cfg["cameras"]:
            rng = np.random.default_rng([seed, int(c["index"])])
            K = K0.copy()
            K[0, 0] *= 1 + rng.normal(0, sim["focal_error"])
            K[1, 1] = K[0, 0] * (1 + rng.normal(0, 0.002))
            K[0, 2] += rng.normal(0, sim["principal_point_error_px"])
            K[1, 2] += rng.normal(0, sim["principal_point_error_px"])
            dist = dist0 * (1 + rng.normal(0, 0.05, size=5))
            R, C = nominal_camera_pose(cfg, c, 0.0)
            R = _rotation(rng, sim["camera_rotation_error_deg"]) @ R
            C = C + origin + rng.normal(0, sim["camera_position_error_mm"], 3)
            self.cameras.append(SimCamera(CameraModel(K, dist, size), R, C, int(c["unit"])))

    def camera_pose(self, k, stage_mm):
        """(R world->camera, camera centre) of camera k with the carriage at stage_mm."""
        c = self.cameras[k]
        return c.R0.T, c.C0 + stage_mm * self.axis

    def laser(self, j, stage_mm):
        """(normal, offset d with n.p = d, fan origin) of unit j's laser in the world at stage_mm."""
        las = self.lasers[j]
        p0 = las.p0 + stage_mm * self.axis
        return las.n, float(las.n @ p0), p0


# ------------------------------------------------------------------------ rasteriser

def _project(camera, pts):
    """camera.project (OpenCV's pinhole + k1 k2 p1 p2 k3 model) in numpy: the renderer
    projects thousands of vertices per frame, where cv2.projectPoints' per-call set-up
    costs more than the arithmetic."""
    if len(camera.dist) != 5 or camera.K[0, 1] != 0:
        return camera.project(pts)
    K, (k1, k2, p1, p2, k3) = camera.K, camera.dist
    x, y = pts[:, 0] / pts[:, 2], pts[:, 1] / pts[:, 2]
    r2 = x * x + y * y
    radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xy2 = 2 * x * y
    xd = x * radial + p1 * xy2 + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + p2 * xy2
    return np.c_[K[0, 0] * xd + K[0, 2], K[1, 1] * yd + K[1, 2]]


def _min3(a):
    """Row minimum of an (N, 3) array (numpy's reduce over a short axis is slow)."""
    return np.minimum(np.minimum(a[:, 0], a[:, 1]), a[:, 2])


def _max3(a):
    return np.maximum(np.maximum(a[:, 0], a[:, 1]), a[:, 2])


def rasterise(uv, depth, size, pixel_ok=None):
    """Pixels covered by triangles: (pixel index, triangle index, depth) for every pair.

    uv: (M, 3, 2) pixel corners, depth: (M, 3).  Pixel centres are integer coordinates
    (OpenCV's convention).  pixel_ok: optional flat bool mask of pixels worth keeping.
    Each triangle's barycentric coordinates are affine in the pixel: their coefficients
    are set up once per triangle (in coordinates local to its box, for precision), so a
    (pixel, triangle) pair costs two multiply-adds per coordinate.
    """
    w, h = size
    e = np.zeros(0, np.int64)
    if len(uv) == 0:
        return e, e, np.zeros(0)
    u, v = uv[:, :, 0], uv[:, :, 1]
    lx0 = np.maximum(np.ceil(_min3(u)), 0).astype(np.int64)
    ly0 = np.maximum(np.ceil(_min3(v)), 0).astype(np.int64)
    bw = np.minimum(np.floor(_max3(u)).astype(np.int64), w - 1) - lx0 + 1
    bh = np.minimum(np.floor(_max3(v)).astype(np.int64), h - 1) - ly0 + 1
    ax, bx, cx = u[:, 0] - lx0, u[:, 1] - lx0, u[:, 2] - lx0     # relative to the box corner
    ay, by, cy = v[:, 0] - ly0, v[:, 1] - ly0, v[:, 2] - ly0
    area = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)
    cnt = np.where((bw > 0) & (bh > 0) & (np.abs(area) > 1e-12), bw * bh, 0)
    if cnt.sum() == 0:
        return e, e, np.zeros(0)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = np.where(cnt > 0, 1.0 / area, 0.0)
    # l0 = w0 / area with w0 = (b - p) x (c - p), l1 likewise from (c, a); l2 = 1 - l0 - l1
    coef = np.stack([(by - cy) * inv, (cx - bx) * inv, (bx * cy - by * cx) * inv,
                     (cy - ay) * inv, (ax - cx) * inv, (cx * ay - cy * ax) * inv], axis=1)
    tri = np.repeat(np.arange(len(uv)), cnt)
    start = np.cumsum(cnt) - cnt
    local = np.arange(len(tri)) - np.repeat(start, cnt)
    ly, lx = np.divmod(local, bw[tri])
    if pixel_ok is not None:
        pix = (ly0[tri] + ly) * w + lx0[tri] + lx
        ok = pixel_ok[pix]
        tri, lx, ly, pix = tri[ok], lx[ok], ly[ok], pix[ok]
    k = coef[tri]
    l0 = k[:, 0] * lx + k[:, 1] * ly + k[:, 2]
    l1 = k[:, 3] * lx + k[:, 4] * ly + k[:, 5]
    l2 = 1.0 - l0 - l1
    eps = -1e-9
    inside = (l0 >= eps) & (l1 >= eps) & (l2 >= eps)
    tri = tri[inside]
    if pixel_ok is None:
        pix = (ly0[tri] + ly[inside]) * w + lx0[tri] + lx[inside]
    else:
        pix = pix[inside]
    dz = depth[tri]
    z = l0[inside] * dz[:, 0] + l1[inside] * dz[:, 1] + l2[inside] * dz[:, 2]
    return pix, tri, z


def zbuffer(pix, tri, z, order_key=None):
    """Nearest triangle per covered pixel: (pixels, triangle ids).

    order_key: optional per-pair key that breaks exact depth ties (lowest first)."""
    if len(pix) == 0:
        return pix, tri
    order = np.lexsort((z, pix)) if order_key is None else np.lexsort((order_key, z, pix))
    p = pix[order]
    first = np.r_[True, p[1:] != p[:-1]]
    return p[first], tri[order][first]


def _box_hits(mask, lo, hi):
    """Whether each box [lo, hi] (pixel corners, inclusive) contains a set pixel of mask."""
    import cv2
    S = cv2.integral(mask.astype(np.uint8))
    x0, y0 = lo[:, 0], lo[:, 1]
    x1, y1 = hi[:, 0] + 1, hi[:, 1] + 1
    return (S[y1, x1] - S[y0, x1] - S[y1, x0] + S[y0, x0]) > 0


class MeshScene:
    """A triangle mesh (the outside of a solid) for the renderer."""

    def __init__(self, vertices, faces):
        self.V = np.ascontiguousarray(vertices, float)
        self.F = np.ascontiguousarray(faces, np.int64)
        t = self.V[self.F]
        n = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
        vol = np.einsum("ij,ij->i", t[:, 0], n).sum()
        if vol < 0:                                 # inward winding: turn it outward
            self.F = self.F[:, ::-1].copy()
            n = -n
        self.N = n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
        self._nv0 = np.einsum("ij,ij->i", self.N, self.V[self.F[:, 0]])
        # shading normals: area-weighted vertex normals, interpolated across each face, as
        # for the smooth skin the facets approximate (flat facets shade a grazing stripe in
        # patches a few facets wide that no foot has)
        vn = np.zeros_like(self.V)
        for j in range(3):
            np.add.at(vn, self.F[:, j], n)
        self.VN = vn / np.maximum(np.linalg.norm(vn, axis=1, keepdims=True), 1e-300)
        e = t[:, [1, 2, 0]] - t
        self.max_edge = float(np.sqrt((e ** 2).sum(axis=2)).max()) if len(t) else 0.0
        self._sweeps = {}

    def laser_image(self, camera, R_wc, C, laser, sigma_mm, peak, albedo, smooth=True):
        """Float image of one laser sheet (n, d, fan origin) on the mesh seen by one camera.

        smooth: shade with interpolated vertex normals (else each facet's own normal)."""
        ln, ld, lo = laser
        w, h = camera.size
        img = np.zeros(h * w)
        slab = 4.0 * sigma_mm
        # lit: faces reaching into the sheet's 4-sigma slab, facing the camera (the mesh is
        # a solid's outside, so back faces are hidden anyway)
        d = self._sweep(ln)[0]
        lit_f = self._faces_along(ln, ld - slab, ld + slab)
        lit_f = lit_f[self._front(lit_f, C)]
        if not len(lit_f):
            return img.reshape(h, w)
        # faces that can hide the stripe lie between its far side and the camera along
        # the laser normal (others cannot be in front of it)
        xs = d[self.F[lit_f]]
        cx = float(C @ ln)
        lo_x, hi_x = min(xs.min(), cx), max(xs.max(), cx)
        near = self._faces_along(ln, lo_x - 1.0, hi_x + 1.0)
        near = near[(self.N @ C)[near] > self._nv0[near]]   # front-facing: N.(C - corner 0) > 0
        vmask = np.zeros(len(self.V), bool)
        vmask[self.F[near].ravel()] = True
        vidx = np.flatnonzero(vmask)
        Vc = np.full((len(self.V), 3), np.nan)
        Vc[vidx] = (self.V[vidx] - C) @ R_wc.T
        uvV = np.full((len(self.V), 2), -1e6)
        okv = vidx[Vc[vidx, 2] > 1.0]
        uvV[okv] = _project(camera, Vc[okv])
        z = Vc[:, 2]

        def faces(ids):
            """Faces ids wholly in front of the camera and touching the image: (ids, corner
            indices, corner depths, pixel box lo, hi)."""
            Fi = self.F[ids]
            zF = z[Fi]
            keep = _min3(zF) > 1.0
            ids, Fi, zF = ids[keep], Fi[keep], zF[keep]
            uF, vF = uvV[:, 0][Fi], uvV[:, 1][Fi]
            lo_ = np.c_[_min3(uF), _min3(vF)]
            hi_ = np.c_[_max3(uF), _max3(vF)]
            inb = (hi_[:, 0] >= 0) & (hi_[:, 1] >= 0) & (lo_[:, 0] <= w - 1) & (lo_[:, 1] <= h - 1)
            return ids[inb], Fi[inb], zF[inb], lo_[inb], hi_[inb]

        # the band: pixels of lit faces
        lit_ids, lit_Fi, lit_z, _, _ = faces(lit_f)
        p1, t1, z1 = rasterise(uvV[lit_Fi], lit_z, camera.size)
        if len(p1) == 0:
            return img.reshape(h, w)
        band = np.zeros(h * w, bool)
        band[p1] = True
        # every other face whose box meets the band competes for its pixels in the z-buffer;
        # only faces with a corner within a face's size of the band's box can (most of the
        # faces before the camera are nowhere near the stripe), which is tested per vertex
        zmin = float(z[okv].min()) if len(okv) else 1.0
        reach = self.max_edge * camera.K[0, 0] / max(zmin, 1.0) + 2.0
        pu, pv = p1 % w, p1 // w
        blo = np.array([pu.min(), pv.min()]) - reach
        bhi = np.array([pu.max(), pv.max()]) + reach
        vnear = np.zeros(len(self.V), bool)
        vnear[okv] = ((uvV[okv] >= blo) & (uvV[okv] <= bhi)).all(axis=1)
        near = near[vnear[self.F[near]].any(axis=1)]
        islit = np.zeros(len(self.F), bool)
        islit[lit_f] = True
        other, Fo, zo, lo_, hi_ = faces(near[~islit[near]])
        bl = np.clip(np.ceil(lo_).astype(np.int64), 0, [w - 1, h - 1])
        bh = np.clip(np.floor(hi_).astype(np.int64), 0, [w - 1, h - 1])
        sel = (bh >= bl).all(axis=1)
        sel[sel] = _box_hits(band.reshape(h, w), bl[sel], bh[sel])
        other, Fo, zo = other[sel], Fo[sel], zo[sel]
        p2, t2, z2 = rasterise(uvV[Fo], zo, camera.size, band)
        f_all = np.r_[lit_ids[t1], other[t2]]
        px, f = zbuffer(np.r_[p1, p2], f_all, np.r_[z1, z2], order_key=f_all)
        rays = camera.ray_map().reshape(-1, 3)[px]
        nw = self.N[f]
        nc = nw @ R_wc.T
        hc = np.einsum("ij,ij->i", nc, Vc[self.F[f, 0]])
        with np.errstate(divide="ignore", invalid="ignore"):
            t = hc / np.einsum("ij,ij->i", nc, rays)
        X = t[:, None] * rays
        p = X @ R_wc + C
        to_las = lo - p
        to_las /= np.linalg.norm(to_las, axis=1, keepdims=True)
        if smooth:
            nw = self._shading_normals(f, p)
        cos_l = np.einsum("ij,ij->i", nw, to_las)
        dist = p @ ln - ld
        val = peak * albedo * np.clip(cos_l, 0, 1) * np.exp(-0.5 * (dist / sigma_mm) ** 2)
        val[~np.isfinite(val) | (t <= 0)] = 0.0
        img[px] = val
        return img.reshape(h, w)

    def _shading_normals(self, f, p):
        """Vertex normals of faces f interpolated at their points p (barycentric)."""
        tri = self.V[self.F[f]]
        a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
        e1, e2, q = b - a, c - a, p - a
        d11, d12, d22 = (np.einsum("ij,ij->i", x, y) for x, y in ((e1, e1), (e1, e2), (e2, e2)))
        q1, q2 = np.einsum("ij,ij->i", q, e1), np.einsum("ij,ij->i", q, e2)
        with np.errstate(divide="ignore", invalid="ignore"):
            den = d11 * d22 - d12 * d12
            l1 = np.clip((d22 * q1 - d12 * q2) / den, 0, 1)
            l2 = np.clip((d11 * q2 - d12 * q1) / den, 0, 1)
        l0 = np.clip(1 - l1 - l2, 0, 1)
        vn = self.VN[self.F[f]]
        n = l0[:, None] * vn[:, 0] + l1[:, None] * vn[:, 1] + l2[:, None] * vn[:, 2]
        n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
        bad = ~np.isfinite(n).all(axis=1)
        n[bad] = self.N[f[bad]]
        return n

    def _front(self, ids, C):
        """Which of the faces ids face the point C."""
        return np.einsum("ij,ij->i", self.N[ids], C - self.V[self.F[ids, 0]]) > 0

    def _sweep(self, n):
        """Per laser normal n (fixed per unit, so cached): n.p of the vertices, and the
        faces sorted by their lowest n.p, for range queries along the stage."""
        key = tuple(np.round(n, 12))
        s = self._sweeps.get(key)
        if s is None:
            d = self.V @ n
            df = d[self.F]
            fmin, fmax = _min3(df), _max3(df)
            order = np.argsort(fmin, kind="stable")
            s = (d, order, fmin[order], fmax[order], float((fmax - fmin).max()))
            self._sweeps[key] = s
        return s

    def _faces_along(self, n, a, b):
        """Faces whose extent along n overlaps [a, b] (n.p min <= b and max >= a)."""
        _, order, fmin, fmax, ext = self._sweep(n)
        i0 = np.searchsorted(fmin, a - ext - 1e-6, "left")
        i1 = np.searchsorted(fmin, b, "right")
        return order[i0:i1][fmax[i0:i1] >= a]


# ------------------------------------------------------------------------ the scene

class VirtualScene:
    """The simulated scanner with a foot in it: images of camera k for a stage position and
    the set of lasers that are on.  Imperfections come from the config's simulator section."""

    def __init__(self, cfg, mesh=None, noise_sigma=None, seed=None, hardware=None):
        self.cfg = cfg
        self.sim = cfg["simulator"]
        self.hw = hardware or SimHardware(cfg)
        self.mesh = mesh
        self.noise = float(self.sim["noise_sigma"] if noise_sigma is None else noise_sigma)
        if seed is None:
            seed = self.sim.get("noise_seed", self.sim["seed"])
        self.rng = np.random.default_rng(seed + 1)
        self._ambient = {}
        self._bank = None

    def ambient(self, k):
        """A smooth ambient-light background of camera k (the same in every frame)."""
        if k not in self._ambient:
            cam = self.hw.cameras[k].camera
            w, h = cam.size
            r = np.random.default_rng(1000 + k)
            u, v = np.meshgrid(np.linspace(0, 1, w), np.linspace(0, 1, h))
            a = float(self.sim["ambient"])
            img = a * (0.7 + 0.3 * np.sin(2 * np.pi * (u * r.uniform(0.5, 1.5) + r.uniform()))
                       * np.cos(2 * np.pi * (v * r.uniform(0.5, 1.5) + r.uniform())))
            self._ambient[k] = img
        return self._ambient[k]

    def _finish(self, img):
        """Sensor noise, then rounding (half to even) and saturation to 8 bits.

        The noise of a frame is a window, at a random offset, of a bank of independent
        normal samples drawn once (four frames' worth): drawing 300 000 normals per frame
        was a third of the cost of a frame.  Two frames share a pixel's sample only if
        their offsets are equal, so the laser-on/off difference keeps independent noise."""
        import cv2
        if self.noise > 0:
            n = img.size
            if self._bank is None or len(self._bank) < 4 * n:
                self._bank = self.rng.standard_normal(4 * n, dtype=np.float32)
            o = int(self.rng.integers(0, len(self._bank) - n))
            noise = self._bank[o:o + n].reshape(img.shape) * np.float32(self.noise)
            return cv2.add(img, noise, dtype=cv2.CV_8U)
        return cv2.add(img, 0.0, dtype=cv2.CV_8U)

    def frame(self, k, stage_mm, lasers_on=()):
        """Camera k's 8-bit image with the carriage at stage_mm and the given lasers on."""
        img = self.ambient(k)
        cam = self.hw.cameras[k]
        R_wc, C = self.hw.camera_pose(k, stage_mm)
        for j in lasers_on:
            if self.mesh is None:
                continue
            las = self.mesh.laser_image(cam.camera, R_wc, C, self.hw.laser(j, stage_mm),
                                        self.hw.sigma_mm, float(self.sim["laser_peak"]),
                                        float(self.sim["albedo"]),
                                        bool(self.sim.get("smooth_shading", True)))
            img = img + las
            self._artefacts(las, img)
        return self._finish(img)

    def _artefacts(self, las, out):
        """A reflection of the stripe, stray light and a glint, as real frames have them
        (added to out in place).  The two blobs are evaluated out to 6 sigma, beyond which
        they would add less than 2e-8 of their gain."""
        h, w = las.shape
        r = self.rng
        ref = self.sim.get("reflection") or {}
        if ref.get("gain", 0) > 0:
            span = int(w * ref.get("fraction", 0.3))
            c0 = int(r.integers(0, max(w - span, 1)))
            off = int(ref.get("offset_px", 30))
            src = las[:h - off, c0:c0 + span] if off > 0 else las[:, c0:c0 + span]
            out[off:, c0:c0 + span] += ref["gain"] * src
        s = self.sim.get("stray_light") or {}
        if s.get("gain", 0) > 0 and r.random() < s.get("probability", 0):
            cx, cy = r.uniform(0, w), r.uniform(0, h)
            _add_blob(out, cx, cy, s["gain"], s["sigma_px"])
        g = self.sim.get("glint") or {}
        if g.get("gain", 0) > 0 and r.random() < g.get("probability", 0):
            top = las.max()
            on = np.argwhere(las > 0.5 * top) if top > 0 else np.zeros((0, 2))
            if len(on):
                cy, cx = on[r.integers(len(on))]
                _add_blob(out, cx, cy, g["gain"], g["sigma_px"])
        return out


def _add_blob(img, cx, cy, gain, sigma):
    """Add gain * exp(-r^2 / 2 sigma^2) around (cx, cy) to img, within 6 sigma."""
    h, w = img.shape
    m = 6.0 * sigma
    x0, x1 = max(int(np.floor(cx - m)), 0), min(int(np.ceil(cx + m)) + 1, w)
    y0, y1 = max(int(np.floor(cy - m)), 0), min(int(np.ceil(cy + m)) + 1, h)
    if x0 >= x1 or y0 >= y1:
        return
    yy, xx = np.ogrid[y0:y1, x0:x1]
    img[y0:y1, x0:x1] += gain * np.exp(-((xx - cx) ** 2 + (yy - cy) ** 2) / (2 * sigma ** 2))


# ------------------------------------------------------------------------ chessboards

def board_object_points(inner, square):
    """Corner coordinates (N, 3) on the board in OpenCV's row-major order, z = 0."""
    cols, rows = inner
    g = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2) * float(square)
    return np.c_[g, np.zeros(len(g))]


def board_image(camera, R_bc, t_bc, inner, square, light, albedo=(0.12, 0.9), noise=0.0,
                rng=None, laser=None, laser_sigma=0.35, laser_peak=180.0, background=8.0):
    """Image of a chessboard at pose (board -> camera rotation R_bc, translation t_bc).

    inner: (cols, rows) inner corners; square in mm.  laser: optional (n, d) sheet in the
    camera frame.  Edges are box-filtered over each pixel's footprint so corners come out
    sub-pixel accurate, as with a real lens's blur.
    """
    cols, rows = inner
    W, H = camera.size
    x0, y0, x1, y1 = _board_box(camera, R_bc, t_bc, inner, square)
    w, h = x1 - x0, y1 - y0
    full = np.full((H, W), float(background))
    if w <= 0 or h <= 0:
        return _finish_board(full, noise, rng)
    rays = camera.ray_map()[y0:y1, x0:x1].reshape(-1, 3)
    nb = R_bc[:, 2]
    M = np.c_[nb, R_bc[:, 0], R_bc[:, 1]] if laser is None else \
        np.c_[nb, R_bc[:, 0], R_bc[:, 1], np.asarray(laser[0], float)]
    P = (M.T @ rays.T).reshape(len(M.T), h, w)           # each ray against the axes needed
    dn = P[0]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (t_bc @ nb) / dn
        a = t * P[1] - t_bc @ R_bc[:, 0]                  # board coordinates of the hit
        b = t * P[2] - t_bc @ R_bc[:, 1]
    margin = 0.8 * square
    on = (t > 0) & (a > -square - margin) & (a < cols * square + margin) & \
         (b > -square - margin) & (b < rows * square + margin)
    wa = np.abs(np.gradient(a, axis=1)) + np.abs(np.gradient(a, axis=0)) + 1e-9
    wb = np.abs(np.gradient(b, axis=1)) + np.abs(np.gradient(b, axis=0)) + 1e-9
    sq = float(square)
    ta = np.clip(2 * (sq / np.pi) * np.sin(np.pi * a / sq) / wa, -1, 1)
    tb = np.clip(2 * (sq / np.pi) * np.sin(np.pi * b / sq) / wb, -1, 1)
    inside = (a > -sq) & (a < cols * sq) & (b > -sq) & (b < rows * sq)
    lo, hi = albedo
    alb = np.where(inside, 0.5 * (lo + hi) - 0.5 * (hi - lo) * ta * tb, hi)
    img = np.where(on, alb * light, background)
    if laser is not None:
        d = laser[1]
        dist = t * P[3] - d
        cos_i = np.abs(dn) / np.linalg.norm(rays, axis=1).reshape(h, w)
        img = img + np.where(on, laser_peak * alb * cos_i * np.exp(-0.5 * (dist / laser_sigma) ** 2), 0)
    full[y0:y1, x0:x1] = np.nan_to_num(img)
    return _finish_board(full, noise, rng)


def _finish_board(img, noise, rng):
    """Sensor noise, rounding (half to even) and saturation to 8 bits, as for scan frames."""
    import cv2
    if noise > 0:
        rng = rng or np.random.default_rng(0)
        n = rng.standard_normal(img.shape, dtype=np.float32)
        n *= np.float32(noise)
        return cv2.add(img.astype(np.float32), n, dtype=cv2.CV_8U)
    return cv2.add(img.astype(np.float32), 0.0, dtype=cv2.CV_8U)


def _board_box(camera, R_bc, t_bc, inner, square, pad=4):
    """Pixel box [x0, x1) x [y0, y1) holding the board and its margin (only its pixels are
    worth computing; the rest of the frame is background).  The outline is sampled along
    its edges, which the lens bends; the whole frame when part of it is behind the camera."""
    cols, rows = inner
    sq = float(square)
    m = 1.8 * sq
    a0, a1, b0, b1 = -m, (cols - 1) * sq + m, -m, (rows - 1) * sq + m
    s = np.linspace(0, 1, 24)
    edge = np.r_[np.c_[a0 + s * (a1 - a0), np.full_like(s, b0)], np.c_[a0 + s * (a1 - a0), np.full_like(s, b1)],
                 np.c_[np.full_like(s, a0), b0 + s * (b1 - b0)], np.c_[np.full_like(s, a1), b0 + s * (b1 - b0)]]
    pc = np.c_[edge, np.zeros(len(edge))] @ np.asarray(R_bc).T + np.asarray(t_bc)
    W, H = camera.size
    if (pc[:, 2] <= 1.0).any():
        return 0, 0, W, H
    uv = camera.project(pc)
    x0 = int(np.clip(np.floor(uv[:, 0].min()) - pad, 0, W))
    x1 = int(np.clip(np.ceil(uv[:, 0].max()) + pad + 1, 0, W))
    y0 = int(np.clip(np.floor(uv[:, 1].min()) - pad, 0, H))
    y1 = int(np.clip(np.ceil(uv[:, 1].max()) + pad + 1, 0, H))
    return x0, y0, x1, y1


def look_at_board(centre_cam, normal_toward_cam, spin_rad, inner, square):
    """Board pose (R_bc, t_bc) with the board's middle at centre_cam, facing the camera."""
    import cv2
    z = -np.asarray(normal_toward_cam, float)
    z /= np.linalg.norm(z)
    x = np.cross([0, 1.0, 0], z)
    if np.linalg.norm(x) < 1e-6:
        x = np.cross([1.0, 0, 0], z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.c_[x, y, z] @ cv2.Rodrigues(np.array([0, 0, spin_rad]))[0]
    mid = np.array([(inner[0] - 1) * square / 2, (inner[1] - 1) * square / 2, 0])
    t = np.asarray(centre_cam, float) - R @ mid
    return R, t


def rig_board_pose(cfg, j):
    """Pose (R board->global, origin) of rig board j: the global frame is the rig's.

    Board j stands at the rig's reference plane x = 0, board_radius_mm from the axis point
    toward unit j, facing the middle of the unit's cameras as designed (one camera: straight
    at it; one ahead of the sheet and one behind: outward, seen by both at the triangulation
    angle).  The rig is a machined part: these poses are known exactly and define the
    scanner's global frame.
    """
    rig = cfg["calibration"]["rig"]
    u = cfg["units"][j]
    lay = cfg["layout"]
    th = np.radians(u["angle_deg"])
    radial = np.array([0.0, np.cos(th), np.sin(th)])
    tangent = np.array([0.0, -np.sin(th), np.cos(th)])
    axis_pt = np.array([0.0, *np.asarray(lay["axis_point_mm"], float)[1:]])
    centre = axis_pt + float(rig["board_radius_mm"]) * radial
    cam = axis_pt + float(lay["camera_radius_mm"]) * radial + [float(u["rig_offset_mm"]), 0, 0]
    z = centre - cam                          # board z points away from the camera(s)
    z /= np.linalg.norm(z)
    x = tangent - (tangent @ z) * z
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.c_[x, y, z]
    inner, sq = rig["inner_corners"], float(rig["square_mm"])
    mid = np.array([(inner[0] - 1) * sq / 2, (inner[1] - 1) * sq / 2, 0])
    return R, centre - R @ mid


# ------------------------------------------------------------------ calibration images

def _board_in_view(camera, R, t, inner, square, margin=15):
    cols, rows = inner
    sq = float(square)
    outer = np.array([[-sq, -sq, 0], [cols * sq, -sq, 0], [cols * sq, rows * sq, 0],
                      [-sq, rows * sq, 0]]) * 1.0
    pc = outer @ R.T + t
    if (pc[:, 2] <= 50).any():
        return False
    uv = camera.project(pc)
    w, h = camera.size
    return bool(((uv >= margin) & (uv <= [w - 1 - margin, h - 1 - margin])).all())


def _random_board(camera, rng, inner, square, centre_fn, tilt_deg=35.0, tries=200):
    """A board pose in view, facing the camera within tilt_deg, middle from centre_fn()."""
    import cv2
    for _ in range(tries):
        c = centre_fn()
        if c is None:
            continue
        to_cam = -c / np.linalg.norm(c)
        tilt = _rotation(rng, tilt_deg / 2)
        R, t = look_at_board(c, tilt @ to_cam, rng.uniform(-0.35, 0.35), inner, square)
        if _board_in_view(camera, R, t, inner, square):
            return R, t
    raise RuntimeError("no board pose in view")


def simulated_calibration_images(cfg, hw=None, noise_sigma=None, seed=0, progress=None):
    """Everything calibration.calibrate() needs, rendered from the simulated hardware.

    Per camera: boards held in front of it (intrinsics), boards held in its unit's laser
    sheet (laser on and off), and the rig at each stage offset of calibration.
    """
    with small_problems():                  # per-pixel products of 3-vectors: no BLAS threads
        return _calibration_images(cfg, hw, noise_sigma, seed, progress)


def _calibration_images(cfg, hw, noise_sigma, seed, progress):
    hw = hw or SimHardware(cfg)
    sim, cc = cfg["simulator"], cfg["calibration"]
    noise = float(sim["noise_sigma"] if noise_sigma is None else noise_sigma)
    rng = np.random.default_rng(seed + 77)
    inner, sq = cc["chessboard"]["inner_corners"], cc["chessboard"]["square_mm"]
    rig = cc["rig"]
    albedo = tuple(sim.get("board_albedo", (0.12, 0.9)))
    ref = float(rig["reference_stage_mm"])
    out = []
    for k, sc in enumerate(hw.cameras):
        cam = sc.camera
        w, h = cam.size

        def centre_free():
            uv = rng.uniform([0.25 * w, 0.25 * h], [0.75 * w, 0.75 * h])
            return rng.uniform(230, 380) * cam.rays(uv)[0]

        intrinsic = []
        for _ in range(int(cc["intrinsic_views"])):
            R, t = _random_board(cam, rng, inner, sq, centre_free)
            intrinsic.append(board_image(cam, R, t, inner, sq, 120.0, albedo, noise, rng))
        R_wc, C = hw.camera_pose(k, ref)
        n_w, d_w, _ = hw.laser(sc.unit, ref)
        n_c, d_c = R_wc @ n_w, d_w - n_w @ C

        def centre_laser():
            uv = rng.uniform([0.3 * w, 0.2 * h], [0.7 * w, 0.8 * h])
            r = cam.rays(uv)[0]
            tt = d_c / (r @ n_c)
            return tt * r if 200 < tt * r[2] < 420 else None

        laser = []
        for _ in range(int(cc["laser_views"])):
            R, t = _random_board(cam, rng, inner, sq, centre_laser, tilt_deg=50.0)
            kw = dict(laser_sigma=hw.sigma_mm, laser_peak=float(sim["laser_peak"]))
            off = board_image(cam, R, t, inner, sq, 60.0, albedo, noise, rng)
            on = board_image(cam, R, t, inner, sq, 60.0, albedo, noise, rng, laser=(n_c, d_c), **kw)
            laser.append((on, off))
        rig_imgs = {}
        Rb, ob = rig_board_pose(cfg, sc.unit)
        for off_mm in cc["stage_axis_offsets_mm"]:
            R_wc, C = hw.camera_pose(k, ref + float(off_mm))
            rig_imgs[float(off_mm)] = board_image(cam, R_wc @ Rb, R_wc @ (ob - C), rig["inner_corners"],
                                                  rig["square_mm"], 120.0, albedo, noise, rng)
        out.append({"intrinsic": intrinsic, "laser": laser, "rig": rig_imgs})
        if progress:
            progress(k + 1, len(hw.cameras), f"rendered calibration views of camera {k}")
    return out
