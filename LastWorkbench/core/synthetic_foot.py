"""A parametric adult foot surface with its feature points known by construction.

Used for the bundled sample scans (resources/samples) and for tests that need a foot
whose landmarks, feature planes and girths are known exactly.  Pure numpy/scipy.

Frame (the project's canonical frame, as in frame.py; the model is built in it):
  origin  the heel point (rearmost point of the heel) projected onto the ground plane;
  +Y      up; the plantar surface touches y = 0 under the heel and the ball (and the
          toe pads), and is raised under the medial arch;
  +Z      from heel to toe along the long axis of the footprint: the area-weighted
          principal axis, in the ground plane, of the surface below 35 % of its height
          (frame.py's rule); the heel point is at x = 0 and the toe tip at
          z = foot_length.  The shape is built about a heel-centre axis and then sheared
          (dx = t z, |t| about 0.001 for the normal foot, 0.035 with hallux valgus) so
          that this axis is exactly +Z;
  +X      Y x Z (right-handed).
Side convention: in this right-handed frame +X is the wearer's LEFT (seen from above
with the toes pointing away, +X is to the left).  So a RIGHT foot has its medial side
(big toe, 1st metatarsal head) at +X and its lateral side at -X; a LEFT foot is the
mirror image x -> -x (medial side at -X), with the triangles reversed so the normals
still point outwards.  medial_sign(side) returns +1 / -1 for code that needs it.

Construction: the surface is skinned over cross-sections perpendicular to Z.  Each
section is a closed convex curve of four superellipse quadrants (medial extreme ->
plantar bottom -> lateral extreme -> dorsal apex, with their own half-axes and
exponents: flat sole, round sides, domed dorsum), then the plantar bottom is lifted
under the medial arch, and smooth bumps are added along the section normal (malleoli;
a bunion on the 1st metatarsal head when asked).  Every quantity is a smooth function
of z (PCHIP through values at the feature fractions, ellipse-like rounding at both
ends).  Above the heel the sections rise into the lower leg, which is cut by the plane
y = top_height: that cut is the open top hole of the surface, as in a real scan.
The ball girth is met by scaling the forefoot height until the perimeter of the oblique
section through the 1st and 5th metatarsal heads (measured on the mesh) equals it.
Sections are closer where the side/plan profiles are steep (heel, toe, leg), and the
points along each section are spaced so that every vertex carries about the same
surface area, as in a real scan; vertex-based statistics (frame.py's PCA) then see
the surface, not the meshing.  The mesh is watertight except for the top cut; caps at
the heel and the toe are fans to the heel point and the toe tip.

Feature fractions of foot length (heel centre 18 %, waist 41 %, 5th metatarsal head
63.5 %, 1st metatarsal head 72.5 %, little-toe prominence 78 %, little-toe tip 82.5 %,
hallux prominence 90 %, toe tip 100 %) are the priors of Chinese last-design texts
quoted in docs/FIELD.md.  The widths, heights and shape values below are plausible
adult (men's size ~265 mm) values chosen for this generator, not a standard.

Public API:
  FootParameters, FootModel, make_foot, simulate_scan_defects, scanner_pose_matrix,
  to_scanner_pose, medial_sign, boundary_loops, plane_section, vertex_normals,
  footprint_axis_shear, write_samples, main
  (python -m LastWorkbench.core.synthetic_foot --out resources/samples)
"""
import argparse
import hashlib
import json
import os
from dataclasses import asdict, dataclass, field

import numpy as np
from scipy.interpolate import PchipInterpolator

__all__ = ["FootParameters", "FootModel", "make_foot", "simulate_scan_defects",
           "scanner_pose_matrix", "to_scanner_pose", "medial_sign", "boundary_loops",
           "plane_section", "vertex_normals", "footprint_axis_shear", "write_samples", "main",
           "SCANNER_POSE", "SAMPLE_SEED"]

_DENSE = 241            # dense samples per quadrant before arc-length resampling
N_AROUND_MIN, N_AROUND_MAX = 24, 180    # points per section when they follow its length
AXIS_TOLERANCE = 5e-4   # |tan| of the footprint axis angle left after alignment (0.03 deg)


@dataclass
class FootParameters:
    """What the synthetic foot is made of (mm, degrees, fractions of foot length)."""
    foot_length: float = 265.0          # heel point to toe tip, along Z
    ball_girth: float = 250.0           # oblique girth through the 1st and 5th MTP points
    ball_width: float = 100.0           # |x(1st MTP) - x(5th MTP)|, without a bunion
    heel_width: float = 65.0            # plan-view width at the heel centre (plane G)
    instep_height: float = 65.0         # dorsal height at instep_fraction
    instep_fraction: float = 0.52
    top_height: float = 110.0           # the scan stops here: y = top_height is the open hole
    arch_height: float = 16.0           # lift of the plantar surface under the medial arch
    heel_point_height: float = 25.0     # height of the rearmost heel point
    toe_tip_height: float = 12.0        # height of the toe tip (front of the hallux)
    side: str = "right"                 # "right" | "left"
    hallux_valgus_deg: float = 0.0      # lateral deviation of the big toe (0 = normal)
    bunion_mm: float = 0.0              # medial bump on the 1st metatarsal head
    heel_start_fraction: float = 0.09   # plane H: the rounded heel meets the ground
    heel_centre_fraction: float = 0.18  # plane G
    waist_fraction: float = 0.41        # plane F
    mtp5_fraction: float = 0.635        # plane E: 5th metatarsal head (lateral ball point)
    mtp1_fraction: float = 0.725        # plane D: 1st metatarsal head (medial ball point)
    little_toe_prominence_fraction: float = 0.78    # plane C
    little_toe_tip_fraction: float = 0.825
    hallux_prominence_fraction: float = 0.90        # plane B
    # the toe tip (plane A) is at 1.0 by definition of the foot length

    def validate(self):
        if self.side not in ("right", "left"):
            raise ValueError(f"side must be 'right' or 'left', not {self.side!r}")
        fr = [0.0, self.heel_start_fraction, self.heel_centre_fraction, self.waist_fraction,
              self.mtp5_fraction, self.mtp1_fraction, self.little_toe_prominence_fraction,
              self.little_toe_tip_fraction, self.hallux_prominence_fraction, 1.0]
        if any(b <= a for a, b in zip(fr, fr[1:])):
            raise ValueError(f"feature fractions must increase from heel to toe: {fr[1:-1]}")
        if not 150 <= self.foot_length <= 350:
            raise ValueError(f"foot_length {self.foot_length} mm is not an adult foot")
        if not (0.3 * self.ball_width < self.heel_width < self.ball_width):
            raise ValueError("heel_width must be narrower than ball_width")
        if not (0 <= self.arch_height < 0.6 * self.instep_height):
            raise ValueError("arch_height must be >= 0 and well below the instep height")
        if not (self.instep_height + 15 < self.top_height < 2.2 * self.instep_height + 80):
            raise ValueError("top_height must be above the instep and below the calf")
        if not (0 <= self.hallux_valgus_deg < 45 and 0 <= self.bunion_mm < 15):
            raise ValueError("hallux_valgus_deg must be in [0, 45) and bunion_mm in [0, 15)")
        if not 0.4 < self.instep_fraction < 0.62:
            raise ValueError("instep_fraction must be between 0.4 and 0.62")
        return self

    def fractions(self):
        return {"I": 0.0, "H": self.heel_start_fraction, "G": self.heel_centre_fraction,
                "F": self.waist_fraction, "E": self.mtp5_fraction, "D": self.mtp1_fraction,
                "C": self.little_toe_prominence_fraction, "B": self.hallux_prominence_fraction,
                "A": 1.0}


@dataclass
class FootModel:
    """The surface and what is known about it by construction (canonical frame, mm).

    landmarks: heel_point (rearmost, plane I), toe_tip (A), hallux_prominence (B, medial
    extreme), little_toe_prominence (C, lateral extreme), little_toe_tip (lateral end of
    the toe front), mtp1_medial_ball_point (D), mtp5_lateral_ball_point (E), waist =
    waist_medial (F, medial border) and waist_lateral, heel_centre (G, on the ground),
    heel_medial / heel_lateral (heel width, below the malleoli), instep_point (top of
    the section at instep_fraction), arch_point (highest downward-facing plantar point
    under the medial arch), medial_malleolus / lateral_malleolus.
    planes: 'I' heel point, 'H' start of the heel part (the rounded heel meets the
    ground), 'G' heel centre, 'F' waist, 'E' 5th MTP, 'D' 1st MTP, 'C' little-toe
    prominence, 'B' hallux prominence, 'A' toe tip (O' is the last's, not the foot's).
    measurements: foot_length, ball_girth (perimeter of the mesh cut by the vertical
    plane through the two ball points), ball_width (x distance of the ball points),
    ball_width_oblique, heel_width, waist_width, instep_height, arch_point_height,
    top_height, footprint_axis_deg (residual angle of the footprint axis, ~0),
    forefoot_height_scale and axis_shear (what the construction had to apply).
    """
    vertices: np.ndarray          # (N, 3) float64
    faces: np.ndarray             # (M, 3) int64, outward normals (counter-clockwise)
    landmarks: dict               # name -> (x, y, z)
    planes: dict                  # feature plane name ('A'..'I') -> z ('O'' is the last's)
    measurements: dict            # name -> value (mm), measured on the surface
    params: FootParameters
    resolution: float
    rings: list = field(repr=False, default=None)     # the skinned sections: (n_i, 3) arrays,
    #   clockwise seen from +Z for a right foot (counter-clockwise for a left one), each at
    #   constant z; their points are vertices of the mesh in this order
    ring_open: np.ndarray = field(repr=False, default=None)  # (S,) True where cut by the top:
    #   then the first and last points are the ends of the cut (the edge between is the hole)

    @property
    def ring_z(self):
        return np.array([r[0, 2] for r in self.rings])

    def summary(self):
        n = [len(r) for r in self.rings]
        return {"vertices": int(len(self.vertices)), "faces": int(len(self.faces)),
                "sections": int(len(self.rings)), "points_per_section": (min(n), max(n))}


def medial_sign(side):
    """+1 if the medial side of a `side` foot is at +x in the canonical frame, else -1."""
    return 1.0 if side == "right" else -1.0


# ----------------------------------------------------------------------- profiles

def _smoother(t):
    t = np.clip(t, 0.0, 1.0)
    return t * t * t * (t * (6 * t - 15) + 10)


def _round(s, q=2.0):
    """End-rounding factor: 0 at s = 0 (vertical tangent), 1 with zero slope at s >= 1."""
    s = np.clip(s, 0.0, 1.0)
    return (1.0 - (1.0 - s) ** q) ** (1.0 / q)


def _pchip(L, pairs):
    f, v = np.array(pairs, dtype=float).T
    return PchipInterpolator(f * L, v, extrapolate=True)


class _Profiles:
    """Every section quantity as a function of z (mm); u is the medial coordinate."""

    def __init__(self, p, forefoot_scale=1.0, axis_shear=0.0):
        self.p = p
        self.axis_shear = axis_shear
        L = self.L = p.foot_length
        W, hw = p.ball_width, 0.5 * p.heel_width
        fr = p.fractions()
        self.zf = {k: v * L for k, v in fr.items()}
        zG, zF, zE, zD = (self.zf[k] for k in "GFED")
        zC, zB = self.zf["C"], self.zf["B"]
        self.z_ltt = p.little_toe_tip_fraction * L
        fG, fF, fE, fD, fC, fB = (fr[k] for k in "GFEDCB")
        fT = p.little_toe_tip_fraction

        # plan outline (u > 0 medial): 43 % of the ball width medial of the axis
        umD, ulE = 0.43 * W, 0.57 * W
        umB = umD - 0.05 * W                      # hallux prominence a little inside the ball
        self.u_tip = umB - 0.13 * W               # toe tip: middle of the hallux
        umF = hw + (umD - hw) * (zF - zG) / (zD - zG) - 0.025 * W   # medial border concave
        ulF = hw + (ulE - hw) * (zF - zG) / (zE - zG)               # lateral border straight
        self.Pm = _pchip(L, [(0, hw), (fG, hw), (fF, umF), (fD, umD), (0.5 * (fD + fB), umB - 1.2),
                             (fB, umB), (1.0, umB)])
        self.Pl = _pchip(L, [(0, hw), (fG, hw), (fF, ulF), (fE, ulE), (0.5 * (fE + fC), ulE - 0.045 * W),
                             (fC, ulE - 0.037 * W), (fT, ulE - 0.05 * W), (1.0, ulE - 0.05 * W)])
        self.z_heel_round = 0.15 * L              # plan-view heel curve

        # side view
        self.y_hp, self.y_tip = p.heel_point_height, p.toe_tip_height
        IH = p.instep_height
        fI = p.instep_fraction
        self.Ptf = _pchip(L, [(0, 0.8 * IH), (0.1, 1.0 * IH), (0.2, 1.15 * IH), (0.3, 1.2 * IH),
                              (0.4, 1.1 * IH), (fI, IH), (0.62, 0.78 * IH), (fD, 0.615 * IH),
                              (0.80, 0.50 * IH), (fB, 0.40 * IH), (0.96, 0.35 * IH), (1.0, 0.33 * IH)])
        self.fore = forefoot_scale
        self.z_ball = 0.5 * (zD + zE)
        self.ball_half = 0.2 * L
        self.z_top_round_heel = 0.06 * L          # the heel point's dome in side view
        self.z_top_round_toe = 0.07 * L           # dorsal rounding of the toe tip
        self.z_pad = L - 0.055 * L                # plantar rounding of the toe tip
        self.sulcus = (0.805 * L, 0.02 * L, 2.5)  # toe sulcus under the toes: z, width, lift
        # the lower leg: a dome over the hindfoot, cut by the top plane
        self.leg = (2.0 * IH, 0.005 * L, 0.085 * L, 0.11 * L, 0.41 * L)
        # heights of the medial / lateral extremes as fractions of the section height
        self.Prm = _pchip(L, [(0, 0.5), (fG, 0.33), (fF, 0.40), (fE, 0.44), (fD, 0.46), (fB, 0.46),
                              (1.0, 0.46)])
        self.Prl = _pchip(L, [(0, 0.5), (fG, 0.33), (fF, 0.22), (fE, 0.29), (fC, 0.36), (1.0, 0.44)])
        # apex and bottom positions across the section (0 lateral .. 1 medial)
        self.Pxa = _pchip(L, [(0, 0.5), (fG, 0.5), (fF, 0.62), (fE, 0.62), (fD, 0.62), (fB, 0.70),
                              (1.0, 0.72)])
        self.Pxb = _pchip(L, [(0, 0.5), (fG, 0.5), (fF, 0.36), (fE, 0.50), (fD, 0.52), (fB, 0.60),
                              (1.0, 0.62)])
        # quadrant exponents: top (dorsum) and bottom (sole)
        self.Pnt = _pchip(L, [(0, 2.0), (0.3, 2.0), (fF, 2.1), (fE, 2.35), (fB, 2.35), (1.0, 2.2)])
        self.Pntl = _pchip(L, [(0, 2.0), (0.3, 2.0), (fF, 1.8), (fE, 2.1), (fB, 2.3), (1.0, 2.2)])
        self.Pnb = _pchip(L, [(0, 2.4), (fG, 3.0), (0.3, 3.3), (fF, 3.6), (fE, 4.0), (fD, 4.0), (fB, 3.2),
                              (1.0, 2.8)])
        # medial arch lift of the plantar surface
        A = p.arch_height
        self.PA = _pchip(L, [(0, 0), (fG + 0.02, 0), (0.29, 0.4 * A), (fF - 0.03, 0.92 * A), (fF, A),
                             (fF + 0.04, 0.92 * A), (0.54, 0.5 * A), (0.63, 0.1 * A), (0.69, 0),
                             (1.0, 0)])
        self.z_arch = 0.405 * L
        # hallux valgus: the toes shear laterally from the 1st MTP forwards
        self.tan_hv = np.tan(np.radians(p.hallux_valgus_deg))
        # dorsal groove between the hallux and the second toe (u, depth, sigma)
        self.groove = (self.u_tip - 0.14 * W, 2.0, 3.5)
        # the lower leg: above the malleoli its sections taper to an elliptic column,
        # centred between the back and front of the cut
        zg = np.linspace(0.0, 0.6 * L, 6001)
        cut = np.flatnonzero(np.diff(np.sign(self.yt(zg) - p.top_height)) != 0)
        if len(cut) != 2:
            raise ValueError("the top plane must cut the leg once (check top_height)")
        self.leg_cut = (float(zg[cut[0]]), float(zg[cut[1]]))
        self.taper = (0.24 * L, 0.35)        # taper starts at this height; Achilles width ratio

    # plan outline
    def um(self, z):
        z = np.asarray(z, float)
        u = self.Pm(z) * _round(z / self.z_heel_round)
        zB = self.zf["B"]
        tip = _round((self.L - z) / (self.L - zB), 2.3)
        return np.where(z > zB, self.u_tip + (u - self.u_tip) * tip, u)

    def ul(self, z):
        z = np.asarray(z, float)
        u = self.Pl(z) * _round(z / self.z_heel_round)
        front = _round((self.L - z) / (self.L - self.z_ltt), 1.8)
        return np.where(z > self.z_ltt, -self.u_tip + (u + self.u_tip) * front, u)

    def shear(self, z, u):
        """Lateral shift of the toes (hallux valgus), 0 behind the 1st MTP.

        The toes turn about the 1st MTP joint (the bend is spread over a few mm): the
        medial border of the hallux turns laterally by about hallux_valgus_deg, the
        lesser toes much less (they are crowded, not moved: the weight falls from 1 at
        the medial ball point to 0.15 at the lateral one).
        """
        d = np.clip(np.asarray(z, float) - self.zf["D"], 0, None)
        b = 6.0
        s = self.tan_hv * (d - b * (1 - np.exp(-d / b)))
        umD, ulE = 0.43 * self.p.ball_width, 0.57 * self.p.ball_width
        w = 0.15 + 0.85 * np.clip((np.asarray(u, float) + ulE) / (umD + ulE), 0, 1)
        return s * w

    # side view
    def yb(self, z):
        z = np.asarray(z, float)
        zH = self.zf["H"]
        y = np.where(z < zH, self.y_hp * (1 - _round(z / zH)), 0.0)
        zs, ws, hs = self.sulcus
        y = y + hs * np.exp(-0.5 * ((z - zs) / ws) ** 2)
        toe = self.y_tip * (1 - _round((self.L - z) / (self.L - self.z_pad)))
        return np.where(z > self.z_pad, np.maximum(y, toe), y)

    def ytf(self, z):
        """Dorsal height of the foot without the leg."""
        z = np.asarray(z, float)
        y = self.Ptf(z)
        y = self.y_hp + (y - self.y_hp) * _round(z / self.z_top_round_heel, 2.2)
        tip = _round((self.L - z) / self.z_top_round_toe)
        y = self.y_tip + (y - self.y_tip) * tip
        if self.fore != 1.0:            # girth tuning: 0 at the instep, 1 at the ball
            b = self.yb(z)
            zi, zb = self.p.instep_fraction * self.L, self.z_ball
            rise = np.sin(0.5 * np.pi * np.clip((z - zi) / (zb - zi), 0, 1)) ** 2
            fall = np.cos(0.5 * np.pi * np.clip((z - zb) / self.ball_half, 0, 1)) ** 2
            w = np.where(z < zb, rise, fall)
            y = b + (y - b) * (1 + (self.fore - 1) * w)
        return y

    def leg_lift(self, z):
        D, a0, a1, f0, f1 = self.leg
        z = np.asarray(z, float)
        return D * _smoother((z - a0) / (a1 - a0)) * (1 - _smoother((z - f0) / (f1 - f0)))

    def yt(self, z):
        return self.ytf(z) + self.leg_lift(z)

    def section_params(self, z):
        z = np.asarray(z, float)
        um, ul = self.um(z), self.ul(z)
        yb, ytf = self.yb(z), self.ytf(z)
        h = ytf - yb
        return dict(z=z, um=um, ul=ul, yb=yb, yt=self.yt(z),
                    ymm=yb + self.Prm(z) * h, yml=yb + self.Prl(z) * h,
                    xa=-ul + (um + ul) * self.Pxa(z), xb=-ul + (um + ul) * self.Pxb(z),
                    nt=self.Pnt(z), ntl=self.Pntl(z), nb=self.Pnb(z), A=np.clip(self.PA(z), 0, None))

    def leg_taper(self, z, y):
        """Width factor of the section at height y (1 below the malleoli)."""
        z1, z2 = self.leg_cut
        y0, kmin = self.taper
        xi = (np.asarray(z, float) - 0.5 * (z1 + z2)) / (0.45 * (z2 - z1))
        tau = kmin + (1 - kmin) * np.exp(-xi ** 4)
        beta = _smoother((y - y0) / (self.p.top_height - y0))
        return 1.0 - beta * (1.0 - tau)

    def bumps(self):
        """(side +1 medial / -1 lateral, z, y, amplitude, sigma_z, sigma_y)."""
        L, p = self.L, self.p
        out = [(+1, 0.20 * L, 0.28 * L, 4.0, 12.0, 9.0),      # medial malleolus: higher, forward
               (-1, 0.15 * L, 0.23 * L, 4.5, 12.0, 9.0)]      # lateral malleolus: lower, back
        if p.bunion_mm > 0:
            zD = self.zf["D"]
            par = self.section_params(np.array([zD]))
            out.append((+1, zD, float(par["ymm"][0]), p.bunion_mm, 9.0, 8.0))
        return out


# ----------------------------------------------------------------------- sections

def _quadrant_t():
    tau = np.linspace(0.0, 1.0, _DENSE)
    return 0.25 * np.pi * (1 - np.cos(np.pi * tau))      # 0 .. pi/2, dense at both ends


def _dense_sections(prof, z):
    """Dense closed section curves (S, P, 2) in (u, y), clockwise from the dorsal apex."""
    q = prof.section_params(z)
    t = _quadrant_t()
    c, s = np.cos(t), np.sin(t)
    col = lambda k: q[k][:, None]
    nt, ntl, nb = col("nt"), col("ntl"), col("nb")
    Ct, St = c ** (2 / nt), s ** (2 / nt)
    Cl, Sl = c ** (2 / ntl), s ** (2 / ntl)
    Cb, Sb = c ** (2 / nb), s ** (2 / nb)
    um, ul, yb, yt = col("um"), -col("ul"), col("yb"), col("yt")   # ul: lateral u (negative)
    ymm, yml, xa, xb, A = col("ymm"), col("yml"), col("xa"), col("xb"), col("A")
    # quadrant 1: apex -> medial extreme (t from pi/2 to 0)
    q1 = (xa + (um - xa) * Ct[:, ::-1], ymm + (yt - ymm) * St[:, ::-1])
    # quadrant 2: medial extreme -> bottom
    q2 = (xb + (um - xb) * Cb, ymm - (ymm - yb) * Sb)
    # quadrant 3: bottom -> lateral extreme
    q3 = (xb + (ul - xb) * Cb[:, ::-1], yml - (yml - yb) * Sb[:, ::-1])
    # quadrant 4: lateral extreme -> apex
    q4 = (xa + (ul - xa) * Cl, yml + (yt - yml) * Sl)
    width = um - ul
    # the arch lifts the medial part of the sole; the more it lifts, the further towards
    # the lateral border it reaches, so the footprint is narrowest where the arch is highest
    v0 = 0.52 - 0.24 * A / max(prof.p.arch_height, 1e-9)
    for qq, sb in ((q2, Sb), (q3, Sb[:, ::-1])):
        v = (qq[0] - ul) / width
        g = _smoother((v - v0) / 0.55)
        qq[1][...] = qq[1] + A * g * sb
    u = np.concatenate([q1[0][:, :-1], q2[0][:, :-1], q3[0][:, :-1], q4[0][:, :-1]], axis=1)
    y = np.concatenate([q1[1][:, :-1], q2[1][:, :-1], q3[1][:, :-1], q4[1][:, :-1]], axis=1)
    zz = np.asarray(z, float)[:, None]
    mid = 0.5 * (um + ul)
    u = mid + (u - mid) * prof.leg_taper(zz, y)
    # bumps along the outward normal (clockwise curve: outward = tangent turned left)
    tu = np.roll(u, -1, axis=1) - np.roll(u, 1, axis=1)
    ty = np.roll(y, -1, axis=1) - np.roll(y, 1, axis=1)
    tl = np.hypot(tu, ty) + 1e-300
    nu, ny = -ty / tl, tu / tl
    du = np.zeros_like(u)
    dy = np.zeros_like(y)
    for sgn, z0, y0, amp, sz, sy in prof.bumps():
        w = amp * np.exp(-0.5 * ((zz - z0) / sz) ** 2 - 0.5 * ((y - y0) / sy) ** 2)
        w = w * np.clip(sgn * nu, 0, None) ** 2
        du += w * nu
        dy += w * ny
    ug, depth, sg = prof.groove
    L = prof.L
    ramp = depth * _smoother((zz - 0.79 * L) / (0.07 * L)) * (1 - _smoother((zz - 0.95 * L) / (0.04 * L)))
    w = -ramp * np.exp(-0.5 * ((u - ug) / sg) ** 2) * np.clip(ny, 0, None) ** 2
    du += w * nu
    dy += w * ny
    u = u + du - prof.shear(zz, u) + prof.axis_shear * zz
    y = y + dy
    return np.stack([u, y], axis=-1)


def _ring_polyline(loop, top):
    """The part of a dense clockwise loop (starting at its apex) below y = top.

    Returns (poly (m, 2), frac (m,), open).  frac is the arc-length fraction around the
    closed loop measured from the apex (from the middle of the cut for a cut loop); it
    is what neighbouring sections are stitched by.  A closed loop's polyline repeats its
    first point at the end; a cut loop's polyline runs from one end of the cut to the
    other (the cut itself, the hole, is not part of it).
    """
    y = loop[:, 1]
    above = y > top
    if not above.any():
        poly = np.vstack([loop, loop[:1]])
        s = np.r_[0, np.cumsum(np.linalg.norm(np.diff(poly, axis=0), axis=1))]
        return poly, s / s[-1], False
    flips = np.count_nonzero(above != np.roll(above, 1))
    if flips != 2 or not above[0]:
        raise RuntimeError("section crosses the top plane more than twice")
    i0 = int(np.argmin(above))                      # first point below the cut
    i1 = len(y) - 1 - int(np.argmin(above[::-1]))   # last point below the cut

    def cross(a, b):
        t = (top - y[a]) / (y[b] - y[a])
        q = loop[a] + t * (loop[b] - loop[a])
        return np.array([q[0], top])

    poly = np.vstack([cross(i0 - 1, i0), loop[i0:i1 + 1], cross(i1, (i1 + 1) % len(y))])
    s = np.r_[0, np.cumsum(np.linalg.norm(np.diff(poly, axis=0), axis=1))]
    cut = np.linalg.norm(poly[0] - poly[-1])
    total = s[-1] + cut
    return poly, (0.5 * cut + s) / total, True


def _ring_samples(poly, frac, opened, density, count):
    """Points along a ring polyline with the given density (points per mm) profile."""
    seg = np.linalg.norm(np.diff(poly, axis=0), axis=1)
    c = np.r_[0, np.cumsum(0.5 * (density[1:] + density[:-1]) * seg)]
    if count is not None:
        m = count
    else:
        m = int(np.clip(round(c[-1]), N_AROUND_MIN, N_AROUND_MAX))
    ct = np.linspace(0, c[-1], m) if opened else (np.arange(m) + 0.5) * c[-1] / m
    # unique, increasing abscissae for the interpolation (density > 0 keeps c increasing)
    pts = np.c_[np.interp(ct, c, poly[:, 0]), np.interp(ct, c, poly[:, 1])]
    return pts, np.interp(ct, c, frac)


def _build_rings(prof, zs, top, spec):
    """Sections at zs; spec = (fixed count or None, step).  With no fixed count the
    points of each ring are spaced so that every vertex carries about step**2 of surface:
    sparse along a ring where the rings are close together (the steep heel and toe ends)."""
    count, step = spec
    dense = _dense_sections(prof, zs)
    polys = [_ring_polyline(loop, top) for loop in dense]
    pts, fracs, opened = [], [], []
    S = len(zs)
    for i, (z, (poly, frac, op)) in enumerate(zip(zs, polys)):
        if count is not None:
            density = np.ones(len(poly))
        else:
            gaps = []
            for j in (i - 1, i + 1):
                if 0 <= j < S:
                    qp, qf, _ = polys[j]
                    qx = np.interp(frac, qf, qp[:, 0], period=1.0)
                    qy = np.interp(frac, qf, qp[:, 1], period=1.0)
                    gaps.append(np.sqrt((qx - poly[:, 0]) ** 2 + (qy - poly[:, 1]) ** 2
                                        + (zs[j] - z) ** 2))
            gap = np.mean(gaps, axis=0)
            spacing = np.clip(step * step / np.maximum(gap, 1e-9), 0.7 * step, 3.0 * step)
            density = 1.0 / spacing
        p, s = _ring_samples(poly, frac, op, density, count)
        if op:
            p[[0, -1], 1] = top
        pts.append(np.c_[p, np.full(len(p), z)])
        fracs.append(s)
        opened.append(op)
    return _Rings(pts, fracs, opened)


def _stations(prof, resolution, top):
    """Section positions: equal steps of side/plan-profile arc length (fine at the ends)."""
    L = prof.L
    zg = L * (0.5 - 0.5 * np.cos(np.linspace(0, np.pi, 40001)))
    q = prof.section_params(zg)
    curves = [q["yb"], np.minimum(q["yt"], top), q["um"], -q["ul"], q["ymm"], q["yml"]]
    dz = np.diff(zg)
    dmax = np.max([np.abs(np.diff(c)) for c in curves], axis=0)
    s = np.r_[0, np.cumsum(np.hypot(dz, dmax))]
    n = max(int(round(s[-1] / resolution)), 20)
    st = (np.arange(n) + 0.5) * s[-1] / n
    return np.interp(st, s, zg)


class _Rings:
    """The sections of the skin: ragged lists of 3D points, their stitch parameters."""

    def __init__(self, pts, fracs, opened):
        self.pts, self.fracs, self.opened = pts, fracs, np.asarray(opened, bool)

    @property
    def counts(self):
        return np.array([len(p) for p in self.pts])


def _ring_count(resolution, n_around):
    """(fixed points per ring or None, spacing): None follows ring length and gaps."""
    return (None if n_around is None else int(n_around), 1.1 * resolution)


def _clean_stations(prof, zs, top, resolution, count):
    """Refine the sections where the ends of the top cut move fast (the cut widens
    quickly behind and in front of the leg), then drop sections that graze the top
    plane (a cut shorter than a fraction of a step, or an apex just under it)."""
    step = 1.1 * resolution
    known = {}

    def ends_of(zz):
        new = np.array([z for z in zz if z not in known])
        if len(new):
            for z, loop in zip(new, _dense_sections(prof, new)):
                poly, _, op = _ring_polyline(loop, top)
                known[z] = (poly[0], poly[-2 if not op else -1], op)
        return [known[z] for z in zz]

    for _ in range(8):
        ends = ends_of(zs)
        add = []
        for i in range(len(zs) - 1):
            (a0, a1, oa), (b0, b1, ob) = ends[i], ends[i + 1]
            if oa or ob:
                jump = max(np.linalg.norm(a0 - b0), np.linalg.norm(a1 - b1))
                if jump > 1.5 * step:
                    add.append(0.5 * (zs[i] + zs[i + 1]))
        if not add:
            break
        zs = np.sort(np.r_[zs, add])
    r = _build_rings(prof, zs, top, count)
    keep = []
    for p, op in zip(r.pts, r.opened):
        if op:
            keep.append(np.linalg.norm(p[0, :2] - p[-1, :2]) >= 0.6 * resolution)
        else:
            keep.append(p[:, 1].max() <= top - 0.05)
    return zs[np.array(keep)]


def _stitch(fa, fb, base_a, base_b, cyclic):
    """Triangles between ring A (lower z) and ring B: a zipper over their parameters.

    Outward for clockwise rings (seen from +z).  cyclic=False stitches two open rings
    from their first to their last points and leaves the hole between the ends open.
    """
    na, nb = len(fa), len(fb)
    if cyclic:
        ka, kb = np.r_[fa[1:], fa[0] + 1.0], np.r_[fb[1:], fb[0] + 1.0]
    else:
        ka, kb = fa[1:], fb[1:]
    keys = np.r_[ka, kb]
    order = np.argsort(keys, kind="stable")
    step_a = order < len(ka)
    i = np.cumsum(step_a) - step_a
    j = np.cumsum(~step_a) - ~step_a
    i_next, j_next = (i + 1) % na, (j + 1) % nb
    a, b = base_a + i % na, base_b + j % nb
    third = np.where(step_a, base_a + i_next, base_b + j_next)
    return np.c_[a, b, third]


def _strip_faces(rings, base=0):
    out, bases = [], base + np.r_[0, np.cumsum(rings.counts)]
    for r in range(len(rings.pts) - 1):
        cyclic = not (rings.opened[r] and rings.opened[r + 1])
        out.append(_stitch(rings.fracs[r], rings.fracs[r + 1], bases[r], bases[r + 1], cyclic))
    return np.concatenate(out).astype(np.int64)


def _assemble(rings, heel_pt, toe_pt):
    verts = np.vstack([heel_pt[None]] + rings.pts + [toe_pt[None]])
    faces = [_strip_faces(rings, base=1)]
    n0 = len(rings.pts[0])
    k = np.arange(n0)
    faces.append(np.c_[np.zeros(n0, np.int64), 1 + k, 1 + (k + 1) % n0])      # heel cap
    n1 = len(rings.pts[-1])
    last = len(verts) - 1 - n1
    tip = len(verts) - 1
    k = np.arange(n1)
    faces.append(np.c_[np.full(n1, tip), last + (k + 1) % n1, last + k])      # toe cap
    return verts, np.concatenate(faces).astype(np.int64)


# ----------------------------------------------------------------------- mesh tools

def _edges(faces):
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    return e


def boundary_loops(faces):
    """Closed loops of boundary edges (edges used by one face), as vertex index arrays."""
    e = _edges(np.asarray(faces, np.int64))
    key = np.sort(e, axis=1)
    key = key[:, 0] * (int(e.max()) + 1) + key[:, 1]
    _, inv, cnt = np.unique(key, return_inverse=True, return_counts=True)
    bnd = e[cnt[inv] == 1]                     # directed, as the faces run
    nxt = {}
    for a, b in bnd.tolist():
        if a in nxt:
            raise ValueError(f"vertex {a} starts two boundary edges (non-manifold boundary)")
        nxt[a] = b
    loops, seen = [], set()
    for start in list(nxt):
        if start in seen:
            continue
        loop, v = [], start
        while v not in seen:
            seen.add(v)
            loop.append(v)
            v = nxt.get(v)
            if v is None:
                raise ValueError("open boundary chain")
        loops.append(np.array(loop, np.int64))
    return loops


def vertex_normals(vertices, faces):
    """Area-weighted unit vertex normals."""
    v = np.asarray(vertices, float)
    tri = v[faces]
    fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    vn = np.zeros_like(v)
    for j in range(3):
        np.add.at(vn, faces[:, j], fn)
    ln = np.linalg.norm(vn, axis=1, keepdims=True)
    return np.divide(vn, ln, out=np.zeros_like(vn), where=ln > 0)


def plane_section(vertices, faces, point, normal):
    """Cut a mesh with a plane: list of (points (m, 3), closed) chains."""
    v = np.asarray(vertices, float)
    f = np.asarray(faces, np.int64)
    n = np.asarray(normal, float)
    n = n / np.linalg.norm(n)
    d = (v - np.asarray(point, float)) @ n
    d = np.where(np.abs(d) < 1e-12, 1e-12, d)
    sd = d[f] > 0
    hit = np.flatnonzero(sd.any(axis=1) & ~sd.all(axis=1))
    segs = []
    for fi in hit:
        tri = f[fi]
        ends = []
        for j in range(3):
            a, b = tri[j], tri[(j + 1) % 3]
            if (d[a] > 0) != (d[b] > 0):
                ends.append((min(a, b), max(a, b)))
        segs.append(ends)
    by_edge = {}
    for si, (e1, e2) in enumerate(segs):
        by_edge.setdefault(e1, []).append(si)
        by_edge.setdefault(e2, []).append(si)

    def point_on(e):
        a, b = e
        t = d[a] / (d[a] - d[b])
        return v[a] + t * (v[b] - v[a])

    used = np.zeros(len(segs), bool)
    chains = []
    for s0 in range(len(segs)):
        if used[s0]:
            continue
        used[s0] = True
        chain = [segs[s0][0], segs[s0][1]]
        for direction in (1, 0):
            while True:
                e = chain[-1] if direction else chain[0]
                nxt = [s for s in by_edge[e] if not used[s]]
                if not nxt:
                    break
                s = nxt[0]
                used[s] = True
                other = segs[s][1] if segs[s][0] == e else segs[s][0]
                if direction:
                    chain.append(other)
                else:
                    chain.insert(0, other)
        closed = chain[0] == chain[-1]
        if closed:
            chain = chain[:-1]
        chains.append((np.array([point_on(e) for e in chain]), closed))
    return chains


def _perimeter(points, closed=True):
    p = np.vstack([points, points[:1]]) if closed else points
    return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())


# ----------------------------------------------------------------------- the foot

def _ball_plane(p1, p5):
    """Vertical plane through the two ball points: (point, unit normal)."""
    d = p1 - p5
    n = np.cross(d, [0.0, 1.0, 0.0])
    return p1, n / np.linalg.norm(n)


def _extreme(prof, z, sign, below=np.inf):
    """Most medial (sign +1) / lateral (-1) point of the section at z, in (u, y, z)."""
    loop = _dense_sections(prof, np.array([z]))[0]
    i = int(np.argmax(np.where(loop[:, 1] < below, sign * loop[:, 0], -np.inf)))
    return np.array([loop[i, 0], loop[i, 1], z])


def _arch_point(prof):
    """Highest downward-facing point of the plantar surface at the arch section."""
    z = prof.z_arch
    loop = _dense_sections(prof, np.array([z]))[0]
    nq = _DENSE - 1
    t = np.roll(loop, -1, axis=0) - np.roll(loop, 1, axis=0)
    ny = t[:, 0] / np.linalg.norm(t, axis=1)
    idx = np.arange(nq, 3 * nq)                  # the two plantar quadrants
    idx = idx[ny[idx] < -0.8]
    i = idx[np.argmax(loop[idx, 1])]
    return np.array([loop[i, 0], loop[i, 1], z])


def _ball_girth(prof, zs, top, count):
    """Girth of the oblique ball section, measured on the mesh strip around the ball."""
    zD, zE = prof.zf["D"], prof.zf["E"]
    sel = zs[(zs > zE - 8) & (zs < zD + 8)]
    rings = _build_rings(prof, sel, top, count)
    faces = _strip_faces(rings)
    verts = np.vstack(rings.pts)
    p1, p5 = _extreme(prof, zD, +1), _extreme(prof, zE, -1)
    pt, nrm = _ball_plane(p1, p5)
    chains = [c for c, closed in plane_section(verts, faces, pt, nrm) if closed]
    best = min(chains, key=lambda c: np.min(np.linalg.norm(c - p1, axis=1)))
    return _perimeter(best), p1, p5


def _tune_forefoot(params, zs, count, axis_shear=0.0, k_start=1.0):
    """Forefoot height scale that gives the requested ball girth (secant iteration)."""
    target, top = params.ball_girth, params.top_height

    def girth(k):
        return _ball_girth(_Profiles(params, k, axis_shear), zs, top, count)[0]

    k0, k1 = k_start, k_start + 0.06
    g0, g1 = girth(k0), girth(k1)
    for _ in range(10):
        if abs(g1 - target) < 0.01 or g1 == g0:
            break
        k2 = float(np.clip(k1 + (target - g1) * (k1 - k0) / (g1 - g0), 0.5, 2.0))
        k0, g0 = k1, g1
        k1, g1 = k2, girth(k2)
    if abs(g1 - target) > 0.5:
        raise ValueError(f"ball girth {target} mm cannot be met with these proportions "
                         f"(got {g1:.1f} mm)")
    return k1


def footprint_axis_shear(vertices, faces, low=0.35):
    """tan of the angle between +Z and the long axis of the footprint.

    The long axis is the area-weighted principal axis, in the ground plane, of the
    surface below `low` times the scan height (the rule of frame.py, weighted by area
    so that it does not depend on how densely the mesh is sampled).  Returned as the
    shear dx/dz that the axis has (x = shear * z along it).
    """
    v = np.asarray(vertices, float)
    tri = v[np.asarray(faces)]
    c = tri.mean(axis=1)
    w = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    keep = c[:, 1] <= low * (v[:, 1].max() - v[:, 1].min()) + v[:, 1].min()
    w, x, z = w[keep], c[keep, 0], c[keep, 2]
    xm, zm = np.average(x, weights=w), np.average(z, weights=w)
    cxz = np.average((x - xm) * (z - zm), weights=w)
    czz, cxx = np.average((z - zm) ** 2, weights=w), np.average((x - xm) ** 2, weights=w)
    theta = 0.5 * np.arctan2(2 * cxz, czz - cxx)
    return float(np.tan(theta))


def make_foot(params=None, resolution=1.0, n_around=None):
    """Build the foot surface: FootModel in the canonical frame (see the module doc).

    params: FootParameters (or a dict of its fields); default: the normal right foot.
    resolution: step between sections along the side/plan profiles and about the
    spacing of points around them, mm (sections are closer at the rounded ends).
    n_around: a fixed number of points per section; by default it follows the section
    length (N_AROUND_MIN..N_AROUND_MAX points), which keeps the vertex density even.
    """
    if isinstance(params, dict):
        params = FootParameters(**params)
    p = (params or FootParameters()).validate()
    if not 0.2 <= resolution <= 10:
        raise ValueError("resolution must be between 0.2 and 10 mm")
    if n_around is not None and not 16 <= int(n_around) <= 2000:
        raise ValueError("n_around must be between 16 and 2000")
    count = _ring_count(resolution, n_around)
    top = p.top_height
    L = p.foot_length

    # section positions from the untuned shape (the tuning only touches the forefoot,
    # the sections that graze the top plane are in the hindfoot)
    prof = _Profiles(p, 1.0)
    zs = _clean_stations(prof, _stations(prof, resolution, top), top, resolution, count)
    # girth tuning, then a shear (dx = t z, about 1 deg at most) that puts the long axis
    # of the footprint on +Z as the canonical frame defines it; then tune again
    k, shear = 1.0, 0.0
    for _ in range(4):
        k = _tune_forefoot(p, zs, count, shear, k)
        prof = _Profiles(p, k, shear)
        rings = _build_rings(prof, zs, top, count)
        heel_pt = np.array([0.0, prof.y_hp, 0.0])
        toe_pt = np.array([prof.u_tip - float(prof.shear(L, prof.u_tip)) + shear * L, prof.y_tip, L])
        verts, faces = _assemble(rings, heel_pt, toe_pt)
        t = footprint_axis_shear(verts, faces)
        if abs(t) < AXIS_TOLERANCE:
            break
        shear -= t
    if _signed_volume(verts, faces) < 0:            # construction is meant to be outward
        raise AssertionError("synthetic foot came out inside-out")

    # landmarks by construction (u = medial coordinate; x = u for a right foot)
    zf = prof.zf
    lm = {"heel_point": heel_pt, "toe_tip": toe_pt}
    lm["hallux_prominence"] = _extreme(prof, zf["B"], +1)
    lm["little_toe_prominence"] = _extreme(prof, zf["C"], -1)
    lm["little_toe_tip"] = _extreme(prof, prof.z_ltt, -1)
    lm["mtp1_medial_ball_point"] = _extreme(prof, zf["D"], +1)
    lm["mtp5_lateral_ball_point"] = _extreme(prof, zf["E"], -1)
    lm["waist_medial"] = _extreme(prof, zf["F"], +1)
    lm["waist"] = lm["waist_medial"]              # plane F on the medial border
    lm["waist_lateral"] = _extreme(prof, zf["F"], -1)
    # heel width is taken below the malleoli
    lm["heel_medial"] = _extreme(prof, zf["G"], +1, below=0.12 * L)
    lm["heel_lateral"] = _extreme(prof, zf["G"], -1, below=0.12 * L)
    loopG = _dense_sections(prof, np.array([zf["G"]]))[0]
    iG = 2 * (_DENSE - 1)                          # the bottom point of the section
    lm["heel_centre"] = np.array([loopG[iG, 0], loopG[iG, 1], zf["G"]])
    zI = p.instep_fraction * L
    loopI = _dense_sections(prof, np.array([zI]))[0]
    iI = int(np.argmax(loopI[:, 1]))
    lm["instep_point"] = np.array([loopI[iI, 0], loopI[iI, 1], zI])
    lm["arch_point"] = _arch_point(prof)
    for name, bump in zip(("medial_malleolus", "lateral_malleolus"), prof.bumps()[:2]):
        sgn, z0, y0 = bump[:3]
        loop = _dense_sections(prof, np.array([z0]))[0]
        side = sgn * (loop[:, 0] - shear * z0) > 0
        i = np.flatnonzero(side)[np.argmin(np.abs(loop[side, 1] - y0))]
        lm[name] = np.array([loop[i, 0], loop[i, 1], z0])

    girth, p1, p5 = _ball_girth(prof, zs, top, count)
    planes = {k_: float(v) for k_, v in zf.items()}
    sgn = medial_sign(p.side)
    meas = {
        "foot_length": float(toe_pt[2] - heel_pt[2]),
        "ball_girth": girth,
        "ball_width": float(p1[0] - p5[0]),
        "ball_width_oblique": float(np.hypot(p1[0] - p5[0], p1[2] - p5[2])),
        "heel_width": float(lm["heel_medial"][0] - lm["heel_lateral"][0]),
        "waist_width": float(lm["waist_medial"][0] - lm["waist_lateral"][0]),
        "instep_height": float(lm["instep_point"][1]),
        "arch_point_height": float(lm["arch_point"][1]),
        "top_height": float(top),
        "footprint_axis_deg": float(np.degrees(np.arctan(footprint_axis_shear(verts, faces)))) * sgn,
        "forefoot_height_scale": float(k),
        "axis_shear": float(shear) * sgn,
    }
    if sgn < 0:
        verts = verts * [-1, 1, 1]
        faces = faces[:, ::-1].copy()
        rings.pts = [r * [-1, 1, 1] for r in rings.pts]
    lm = {k_: tuple(float(c) for c in np.asarray(v) * [sgn, 1, 1]) for k_, v in lm.items()}
    return FootModel(verts, faces, lm, planes, meas, p, float(resolution),
                     rings.pts, rings.opened)


def _signed_volume(verts, faces):
    """Volume with the open top closed by a fan to each hole's centroid."""
    v = np.asarray(verts, float)
    f = [np.asarray(faces)]
    extra = [v]
    n0 = len(v)
    for loop in boundary_loops(faces):
        c = v[loop].mean(axis=0)
        extra.append(c[None])
        ci = n0 + len(extra) - 2
        f.append(np.c_[np.full(len(loop), ci), np.roll(loop, -1), loop])
    v = np.vstack(extra)
    tri = v[np.concatenate(f)]
    return float(np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() / 6)


# ----------------------------------------------------------------------- scan realism

def simulate_scan_defects(model, noise_sigma=0.05, hole=("arch", 1.0), rng=0):
    """A scanned-looking copy: (vertices, faces).

    noise_sigma: Gaussian noise along the vertex normals, mm (0 for none).
    hole: ("arch", size) removes a patch of the plantar surface under the medial arch
    (a scanner standing below the foot cannot see up there), about 64 x 29 mm times
    size; None keeps the surface whole.  The patch is a topological disc: the result
    has exactly two boundary loops (top cut, arch hole); unused vertices are dropped.
    rng: seed or numpy Generator.
    """
    gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    v = np.array(model.vertices, float)
    f = np.array(model.faces, np.int64)
    if noise_sigma:
        v = v + gen.normal(0.0, noise_sigma, len(v))[:, None] * vertex_normals(v, f)
    if hole is None:
        return v, f
    kind, size = hole if isinstance(hole, (tuple, list)) else (hole, 1.0)
    if kind != "arch":
        raise ValueError(f"unknown hole kind {kind!r}")
    a = np.asarray(model.landmarks["arch_point"])
    L = model.params.foot_length
    rz, rx = 0.12 * L * size, 0.055 * L * size
    # centred a little lateral of the arch point: the medial wall bounds it on that side
    cx = a[0] - medial_sign(model.params.side) * 0.3 * rx
    mv = model.vertices
    inside_v = (((mv[:, 2] - a[2]) / rz) ** 2 + ((mv[:, 0] - cx) / rx) ** 2 < 1) \
        & (mv[:, 1] < a[1] + 8)
    nrm = np.cross(mv[f[:, 1]] - mv[f[:, 0]], mv[f[:, 2]] - mv[f[:, 0]])
    down = nrm[:, 1] < -0.3 * np.linalg.norm(nrm, axis=1)
    sel = inside_v[f].all(axis=1) & down
    sel = _regularise_patch(f, sel, len(v))
    f = f[~sel]
    used = np.zeros(len(v), bool)
    used[f.ravel()] = True
    remap = np.cumsum(used) - 1
    return v[used], remap[f].astype(np.int64)


def _regularise_patch(faces, sel, nv):
    """Grow a face selection until removing it leaves a manifold with one extra hole."""
    for _ in range(50):
        changed = False
        # kept faces sharing two or three edges with the selection are swallowed
        e = np.sort(_edges(faces), axis=1)
        key = e[:, 0] * nv + e[:, 1]
        m = len(faces)
        fid = np.tile(np.arange(m), 3)
        sel_keys = np.unique(key[sel[fid]])
        touch = np.isin(key, sel_keys).reshape(3, m).sum(axis=0)
        add = ~sel & (touch >= 2)
        # vertices where selected and kept faces alternate more than once (bow ties)
        vsel = np.zeros(nv, int)
        vall = np.zeros(nv, int)
        for j in range(3):
            np.add.at(vsel, faces[sel, j], 1)
            np.add.at(vall, faces[:, j], 1)
        mixed = (vsel > 0) & (vsel < vall)
        cand = np.flatnonzero(mixed)
        kept = faces[~sel]
        # count boundary edges of the kept mesh at each mixed vertex: > 2 means a bow tie
        ke = np.sort(_edges(kept), axis=1)
        kk, kc = np.unique(ke[:, 0] * nv + ke[:, 1], return_counts=True)
        be = np.c_[kk // nv, kk % nv][kc == 1]
        deg = np.zeros(nv, int)
        np.add.at(deg, be.ravel(), 1)
        bow = cand[deg[cand] > 2]
        if len(bow):
            add |= np.isin(faces, bow).any(axis=1)
        if add.any():
            sel = sel | add
            changed = True
        if not changed:
            break
    return sel


# ----------------------------------------------------------------------- scanner pose

# canonical (heel point on the ground, x across, y up, z heel->toe) to the scanner's
# frame: the foot lies along the scanner's +x with +z up, turned 6 deg about the
# scanner's vertical (yaw) and tilted 1.5 deg about its x axis (an unlevelled plate),
# with the heel point at (-118, 21.5, 4) mm (platform centre at the scanner origin).
SCANNER_POSE = {"yaw_deg": 6.0, "tilt_deg": 1.5, "offset": (-118.0, 21.5, 4.0)}
SAMPLE_SEED = 20090417


def scanner_pose_matrix(yaw_deg=6.0, tilt_deg=1.5, offset=(-118.0, 21.5, 4.0)):
    """4x4 rigid transform from canonical to scanner coordinates (p_s = T @ [p_c, 1])."""
    base = np.array([[0.0, 0.0, 1.0],      # scanner x = canonical z (heel -> toe)
                     [1.0, 0.0, 0.0],      # scanner y = canonical x
                     [0.0, 1.0, 0.0]])     # scanner z = canonical y (up)
    a, b = np.radians(yaw_deg), np.radians(tilt_deg)
    yaw = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    tilt = np.array([[1, 0, 0], [0, np.cos(b), -np.sin(b)], [0, np.sin(b), np.cos(b)]])
    T = np.eye(4)
    T[:3, :3] = tilt @ yaw @ base
    T[:3, 3] = offset
    return T


def to_scanner_pose(vertices, yaw_deg=6.0, tilt_deg=1.5, offset=(-118.0, 21.5, 4.0)):
    """Move canonical-frame points into the scanner pose: (points, 4x4 transform)."""
    T = scanner_pose_matrix(yaw_deg, tilt_deg, offset)
    v = np.asarray(vertices, float)
    return v @ T[:3, :3].T + T[:3, 3], T


# ----------------------------------------------------------------------- samples

SAMPLE_RESOLUTION = 1.25     # about 78k triangles per sample
SAMPLES = (
    {"file": "foot_right.stl", "params": {"side": "right"}},
    {"file": "foot_hallux_valgus_left.ply",
     "params": {"side": "left", "hallux_valgus_deg": 20.0, "bunion_mm": 6.0, "ball_girth": 260.0}},
)


def _jsonable(x):
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple, np.ndarray)):
        return [_jsonable(v) for v in np.asarray(x).tolist()] if isinstance(x, np.ndarray) \
            else [_jsonable(v) for v in x]
    if isinstance(x, (np.floating, float)):
        return round(float(x), 6)
    if isinstance(x, (np.integer,)):
        return int(x)
    return x


def write_samples(out_dir, resolution=SAMPLE_RESOLUTION):
    """Write the bundled sample scans and samples.json into out_dir; returns the json dict."""
    from .scanio import write_ply, write_stl
    from .atomic import atomic_open
    os.makedirs(out_dir, exist_ok=True)
    T = scanner_pose_matrix(**SCANNER_POSE)
    info = {
        "generator": "python -m LastWorkbench.core.synthetic_foot --out resources/samples",
        "frame": ("canonical: origin = heel point projected on the ground plane, +Y up, "
                  "+Z heel->toe, +X = Y x Z; right foot medial side at +X, left at -X"),
        "transform": "p_scanner = canonical_to_scanner @ [x, y, z, 1] (mm)",
        "planes": "feature planes A..I of ALGORITHM.md 3.2 as canonical z (mm); O' is the "
                  "last's toe end and does not exist on a foot",
        "samples": [],
    }
    for spec in SAMPLES:
        params = FootParameters(**spec["params"])
        model = make_foot(params, resolution=resolution)
        noise, hole = 0.05, ("arch", 1.0)
        v, f = simulate_scan_defects(model, noise_sigma=noise, hole=hole, rng=SAMPLE_SEED)
        vs, _ = to_scanner_pose(v, **SCANNER_POSE)
        path = os.path.join(out_dir, spec["file"])
        if path.endswith(".stl"):
            write_stl(path, vs, f, binary=True)
        else:
            write_ply(path, vs, f, binary=True, comments=(
                "LastWorkbench synthetic foot: left, hallux valgus 20 deg, bunion 6 mm",
                "units mm; scanner pose; see samples.json"))
        with open(path, "rb") as fh:
            digest = hashlib.sha256(fh.read()).hexdigest()
        info["samples"].append({
            "file": spec["file"],
            "format": "binary STL" if path.endswith(".stl") else "binary PLY",
            "sha256": digest,
            "parameters": asdict(params),
            "resolution_mm": resolution,
            "defects": {"noise_sigma_mm": noise, "noise_along": "vertex normals",
                        "hole": list(hole), "rng_seed": SAMPLE_SEED,
                        "faces_removed": int(len(model.faces) - len(f))},
            "pose": dict(SCANNER_POSE),
            "canonical_to_scanner": T,
            "vertices": int(len(vs)), "triangles": int(len(f)),
            "landmarks": model.landmarks,
            "planes": model.planes,
            "measurements": model.measurements,
        })
    info = _jsonable(info)
    with atomic_open(os.path.join(out_dir, "samples.json"), "w") as fh:
        json.dump(info, fh, indent=1, sort_keys=False)
        fh.write("\n")
    return info


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m LastWorkbench.core.synthetic_foot",
                                 description="Write the synthetic sample foot scans.")
    ap.add_argument("--out", default="resources/samples", help="output folder")
    ap.add_argument("--resolution", type=float, default=SAMPLE_RESOLUTION,
                    help="section step in mm (default %(default)s)")
    args = ap.parse_args(argv)
    info = write_samples(args.out, args.resolution)
    for s in info["samples"]:
        size = os.path.getsize(os.path.join(args.out, s["file"]))
        print(f"{s['file']}: {s['triangles']} triangles, {s['vertices']} vertices, "
              f"{size / 1e6:.2f} MB, ball girth {s['measurements']['ball_girth']:.1f} mm")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
