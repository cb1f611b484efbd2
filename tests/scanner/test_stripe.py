"""Stripe centres: sub-pixel accuracy on synthetic stripes of known centre, and rejection."""
import numpy as np
import pytest

from LastWorkbench.core.scanning.stripe import StripeParams, extract, laser_difference

H, W = 480, 640


def stripe_frames(centre_fn, sigma=1.5, peak=150.0, noise=2.0, seed=0, extra=None):
    rng = np.random.default_rng(seed)
    u = np.arange(W)
    v = np.arange(H)[:, None]
    c, slope = centre_fn(u)
    dist = (v - c) / np.sqrt(1 + slope ** 2)          # perpendicular distance to the line
    img = peak * np.exp(-0.5 * (dist / sigma) ** 2)
    amb = 30 + 10 * np.sin(u / 50.0)[None, :] * np.ones((H, 1))
    on = amb + img + (extra if extra is not None else 0) + noise * rng.standard_normal((H, W))
    off = amb + noise * rng.standard_normal((H, W))
    q = lambda x: np.clip(np.rint(x), 0, 255).astype(np.uint8)   # noqa: E731
    return q(on), q(off)


@pytest.mark.parametrize("method", ["centroid", "steger"])
@pytest.mark.parametrize("slope,sigma", [(0.0, 1.0), (0.0, 1.5), (0.25, 1.5), (-0.6, 1.2)])
def test_subpixel_accuracy(method, slope, sigma):
    a = 240.37
    on, off = stripe_frames(lambda u: (a + slope * (u - 320), slope), sigma, seed=int(10 * sigma))
    s = extract(laser_difference(on, off), on, StripeParams(method=method))
    assert len(s.uv) > 0.7 * W
    u, v = s.uv.T
    err = (v - (a + slope * (u - 320))) / np.sqrt(1 + slope ** 2)
    assert np.abs(err.mean()) < 0.03
    assert np.sqrt(np.mean(err ** 2)) < 0.1
    assert np.abs(err).max() < 0.25


def test_curved_stripe_subpixel():
    on, off = stripe_frames(lambda u: (200 + 80 * np.sin(u / 150.0), 80 / 150.0 * np.cos(u / 150.0)))
    s = extract(laser_difference(on, off), on, StripeParams(method="steger"))
    u, v = s.uv.T
    # distance to the curve along the normal ~ vertical offset * cos(slope)
    slope = 80 / 150.0 * np.cos(u / 150.0)
    err = (v - (200 + 80 * np.sin(u / 150.0))) / np.sqrt(1 + slope ** 2)
    assert np.sqrt(np.mean(err ** 2)) < 0.1


def test_saturated_columns_rejected():
    on, off = stripe_frames(lambda u: (240.0 + 0 * u, 0.0), peak=150)
    on[236:245, 100:160] = 255                       # a glint: clipped, flat-topped profile
    s = extract(laser_difference(on, off), on, StripeParams())
    assert s.rejected["saturated"] >= 50
    assert not np.isin(np.arange(100, 160), s.columns).any()


def test_reflection_rejected_or_ignored():
    v = np.arange(H)[:, None]
    refl = np.zeros((H, W))
    refl[:, 300:400] = 120 * np.exp(-0.5 * ((v - 300) / 1.5) ** 2)   # strong second stripe
    weak = np.zeros((H, W))
    weak[:, 50:150] = 40 * np.exp(-0.5 * ((v - 300) / 1.5) ** 2)     # a faint reflection
    on, off = stripe_frames(lambda u: (240.0 + 0 * u, 0.0), extra=refl + weak)
    s = extract(laser_difference(on, off), on, StripeParams())
    assert s.rejected["ambiguous"] >= 90                 # comparable peaks: no guess
    assert not np.isin(np.arange(305, 395), s.columns).any()
    faint = np.isin(s.columns, np.arange(60, 140))
    assert faint.sum() > 60 and np.abs(s.uv[faint, 1] - 240).max() < 0.3   # main stripe wins


def test_stray_light_blob_is_not_a_stripe():
    yy, xx = np.mgrid[:H, :W]
    blob = 90 * np.exp(-((xx - 500) ** 2 + (yy - 100) ** 2) / (2 * 25.0 ** 2))
    on, off = stripe_frames(lambda u: (400.0 + 0 * u, 0.0), peak=0.0, extra=blob)
    s = extract(laser_difference(on, off), on, StripeParams())
    assert len(s.uv) == 0
    assert s.rejected["ambiguous"] + s.rejected["width"] >= 50     # too wide to be the laser


def test_stray_light_under_stripe_does_not_bias():
    yy, xx = np.mgrid[:H, :W]
    blob = 60 * np.exp(-((xx - 320) ** 2 + (yy - 250) ** 2) / (2 * 25.0 ** 2))
    on, off = stripe_frames(lambda u: (240.0 + 0 * u, 0.0), extra=blob)
    s = extract(laser_difference(on, off), on, StripeParams(method="centroid"))
    near = np.abs(s.columns - 320) < 30
    assert near.sum() > 40
    assert np.abs(s.uv[near, 1] - 240).max() < 0.15


@pytest.mark.parametrize("row", [0, 1, 3, H - 4, H - 2, H - 1])
@pytest.mark.parametrize("method", ["centroid", "steger"])
def test_stripe_at_the_image_edge_never_indexes_outside(row, method):
    on, off = stripe_frames(lambda u: (row + 0.0 * u, 0.0))
    s = extract(laser_difference(on, off), on, StripeParams(method=method))   # no IndexError
    assert s.rejected["border"] > 0 or len(s.uv) == 0 or np.all(np.abs(s.uv[:, 1] - row) < 3)
    assert np.all((s.uv >= 0) & (s.uv <= [W - 1, H - 1]))


def test_cut_stripe_ends_are_trimmed():
    on, off = stripe_frames(lambda u: (240.0 + 0 * u, 0.0))
    on[:, 300:] = off[:, 300:]                      # the stripe ends (an occluding edge)
    s = extract(laser_difference(on, off), on, StripeParams())
    assert s.columns.max() <= 300 - StripeParams().end_trim_px


def test_dark_frame_gives_nothing():
    z = np.zeros((H, W), np.uint8)
    s = extract(laser_difference(z, z), z, StripeParams(method="steger"))
    assert len(s.uv) == 0


def test_colour_frames_use_the_red_channel():
    on, off = stripe_frames(lambda u: (240.3 + 0 * u, 0.0))
    on3 = np.dstack([off, off, on])                 # BGR: the laser only in red
    off3 = np.dstack([off, off, off])
    s = extract(laser_difference(on3, off3, "red"), on3[:, :, 2], StripeParams())
    assert len(s.uv) > 500 and abs(np.median(s.uv[:, 1]) - 240.3) < 0.05


# --- the wide, dim stripes of a sheet grazing the heel and toe caps (scanner config values)

CAP = dict(threshold=10, max_sigma_px=10, max_window_px=24, detect_blur_px=2, centroid_blur_px=1,
           track_px=3, step_sigmas=1.0, end_trim_px=3, max_skew=0.6)


@pytest.mark.parametrize("method", ["centroid", "steger"])
@pytest.mark.parametrize("sigma,peak", [(4.0, 20.0), (7.0, 14.0)])
def test_wide_dim_stripe_found_and_centred(method, sigma, peak):
    """A stripe 4-7 px wide (sigma) peaking at 14-20 grey levels over noise of 2: the window
    grows to hold it (the sharp-stripe settings, a 5 px window and a 4 px width limit, keep
    none of it), Steger works at a scale matched to it.  The centre is unbiased; its scatter
    is the sensor noise's over so faint a profile (about a tenth of its width for the
    centroid, a fifth of a pixel for Steger, which keeps the columns it agrees with)."""
    a, slope = 251.3, 0.2
    on, off = stripe_frames(lambda u: (a + slope * (u - 320), slope), sigma, peak=peak,
                            seed=int(sigma))
    s = extract(laser_difference(on, off), on, StripeParams(method=method, **CAP))
    assert len(s.uv) > (0.9 if method == "centroid" else 0.4) * W
    u, v = s.uv.T
    err = (v - (a + slope * (u - 320))) / np.sqrt(1 + slope ** 2)
    bound = 0.1 * sigma + 0.05 if method == "centroid" else 0.2
    assert abs(err.mean()) < 0.05
    assert np.sqrt(np.mean(err ** 2)) < bound
    assert np.abs(err).max() < 4 * bound
    old = extract(laser_difference(on, off), on, StripeParams(method=method))
    assert len(old.uv) < 0.1 * len(s.uv)


def test_steep_stripe_is_one_run():
    """A stripe crossing the columns at 3 px per column: its column profiles are 3 times as
    wide, and neighbouring centres 3 px apart still belong to one run (step_sigmas)."""
    slope = 3.0
    on, off = stripe_frames(lambda u: (240 + slope * (u - 320), slope + 0 * u), 1.2)
    s = extract(laser_difference(on, off), on, StripeParams(**CAP))
    assert len(s.uv) > 60                            # the rows 60-420 it crosses
    u, v = s.uv.T
    err = (v - (240 + slope * (u - 320))) / np.sqrt(1 + slope ** 2)
    assert np.sqrt(np.mean(err ** 2)) < 0.1
    chopped = extract(laser_difference(on, off), on, StripeParams(**{**CAP, "step_sigmas": 0.0}))
    assert len(chopped.uv) == 0                      # a 1.5 px step limit breaks every column


def test_broad_stray_light_is_no_competing_stripe():
    """Stray light (a blob 25 px wide) next to a dim stripe is no second peak: the columns
    are kept, and where it lies on the stripe the centre is not pulled."""
    yy, xx = np.mgrid[:H, :W]
    blob = 45 * np.exp(-((xx - 320) ** 2 + (yy - 300) ** 2) / (2 * 25.0 ** 2))
    on, off = stripe_frames(lambda u: (240.0 + 0 * u, 0.0), sigma=2.0, peak=50, extra=blob)
    s = extract(laser_difference(on, off), on, StripeParams(**CAP))
    near = np.abs(s.columns - 320) < 60
    assert near.sum() > 100 and s.rejected["ambiguous"] < 10
    assert np.abs(s.uv[near, 1] - 240).max() < 0.3


def test_reflection_along_a_tracked_stripe():
    """A strong reflection (80 % of the stripe) over 100 columns in the middle of a stripe:
    those columns continue the stripe of their neighbours and keep its centre; a reflection
    with no stripe of accepted columns beside it stays rejected."""
    v = np.arange(H)[:, None]
    refl = np.zeros((H, W))
    refl[:, 300:400] = 120 * np.exp(-0.5 * ((v - 300) / 1.5) ** 2)
    on, off = stripe_frames(lambda u: (240.0 + 0 * u, 0.0), extra=refl)
    s = extract(laser_difference(on, off), on, StripeParams(**CAP))
    mid = (s.columns >= 300) & (s.columns < 400)
    assert mid.sum() > 90 and np.abs(s.uv[mid, 1] - 240).max() < 0.2
    refl_all = np.zeros((H, W))
    refl_all[:, :] = 120 * np.exp(-0.5 * ((v - 300) / 1.5) ** 2)
    on, off = stripe_frames(lambda u: (240.0 + 0 * u, 0.0), extra=refl_all)
    s = extract(laser_difference(on, off), on, StripeParams(**CAP))
    assert len(s.uv) == 0 and s.rejected["ambiguous"] > 500


def test_profile_cut_along_the_stripe_is_rejected():
    """Where an edge (a hole's rim) runs along the stripe and hides one side of it, the
    lopsided profiles' centres would be biased by half a width: they are rejected."""
    on, off = stripe_frames(lambda u: (240.3 + 0 * u, 0.0), sigma=1.5)
    on[241:, 250:350] = off[241:, 250:350]           # the lower half of the stripe is gone
    s = extract(laser_difference(on, off), on, StripeParams(**CAP))
    cut = (s.columns >= 250) & (s.columns < 350)
    assert s.rejected["asymmetric"] > 80 and cut.sum() < 5
    assert np.abs(s.uv[~cut, 1] - 240.3).max() < 0.3


def test_stripe_over_bright_stray_light_is_found():
    """Stray light brighter than a dim stripe just below it wins each column's maximum:
    the search on the top-hat (background_px) finds the stripe there, unbiased."""
    yy, xx = np.mgrid[:H, :W]
    blob = 90 * np.exp(-((xx - 320) ** 2 + (yy - 262) ** 2) / (2 * 25.0 ** 2))
    on, off = stripe_frames(lambda u: (240.0 + 0 * u, 0.0), sigma=2.0, peak=35, extra=blob)
    plain = extract(laser_difference(on, off), on, StripeParams(**CAP))
    s = extract(laser_difference(on, off), on, StripeParams(**CAP, background_px=30))
    near = lambda st: np.abs(st.columns - 320) < 40          # noqa: E731
    assert near(plain).sum() < 10                    # lost under the blob
    assert near(s).sum() > 25 and np.abs(s.uv[near(s), 1] - 240).max() < 0.3
    far, far0 = np.abs(s.columns - 320) > 100, np.abs(plain.columns - 320) > 100
    assert far.sum() > 400 and np.allclose(s.uv[far], plain.uv[far0])   # elsewhere unchanged


@pytest.mark.parametrize("gain,dv", [(60, 1.5), (90, 2.0), (200, 1.0)])
def test_glint_on_the_stripe_is_cut_out(gain, dv):
    """A specular glint (2 px) on the stripe, off its centre by dv rows: unsaturated it
    pulls the centre by up to a pixel; the columns holding its light (glint_ratio) are
    dropped, and the hole it leaves in a stripe that carries on is trimmed by hole_trim_px,
    not end_trim_px: a hole of 9-13 columns, not 20."""
    yy, xx = np.mgrid[:H, :W]
    g = gain * np.exp(-((xx - 320) ** 2 + (yy - 240 - dv) ** 2) / (2 * 2.0 ** 2))
    on, off = stripe_frames(lambda u: (240.0 + 0 * u, 0.0), sigma=2.0, peak=60, extra=g)
    base = {**CAP, "end_trim_px": 5}
    plain = extract(laser_difference(on, off), on, StripeParams(**base))
    s = extract(laser_difference(on, off), on,
                StripeParams(**base, glint_ratio=1.5, hole_px=12, hole_trim_px=2))
    if gain < 200:                                   # (saturated, it was rejected anyway)
        assert np.abs(plain.uv[:, 1] - 240).max() > 0.6
    assert np.abs(s.uv[:, 1] - 240).max() < 0.25
    missing = set(range(290, 351)) - set(s.columns.tolist())
    assert 5 <= len(missing) <= 13
    cut = extract(laser_difference(on, off), on, StripeParams(**base, glint_ratio=1.5))
    assert len(set(range(290, 351)) - set(cut.columns.tolist())) > len(missing) + 4
