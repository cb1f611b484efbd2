"""`lastwb calibrate`: scanner calibration from chessboard images (rendered or captured)."""
import glob
import os
import sys

from LastWorkbench.cli.main import Progress
from LastWorkbench.core.errors import InputError, LastWBError


def load_image_dir(folder, cfg):
    """Images in the layout calibrate() expects, from a folder:

    cameraK/intrinsic_*.png, cameraK/laser_NN_on.png + laser_NN_off.png (boards in the sheet
    of camera K's unit), cameraK/rig_<offset mm>.png (offset relative to
    calibration.rig.reference_stage_mm), one folder per camera of the config.
    """
    import cv2
    out = []
    for k in range(len(cfg["cameras"])):
        d = os.path.join(folder, f"camera{k}")
        if not os.path.isdir(d):
            raise InputError(d, "missing folder (one cameraK folder per camera)")

        def rd(p):
            img = cv2.imread(p, cv2.IMREAD_GRAYSCALE)
            if img is None:
                raise InputError(p, "cannot read the image")
            return img
        intr = [rd(p) for p in sorted(glob.glob(os.path.join(d, "intrinsic_*.png")))]
        laser = []
        for on in sorted(glob.glob(os.path.join(d, "laser_*_on.png"))):
            off = on[:-len("_on.png")] + "_off.png"
            laser.append((rd(on), rd(off)))
        rig = {}
        for p in glob.glob(os.path.join(d, "rig_*.png")):
            try:
                rig[float(os.path.basename(p)[4:-4])] = rd(p)
            except ValueError:
                raise InputError(p, "rig image names are rig_<stage offset mm>.png") from None
        out.append({"intrinsic": intr, "laser": laser, "rig": rig})
    return out


def save_image_dir(folder, images):
    import cv2

    from LastWorkbench.core.atomic import atomic_path
    for k, im in enumerate(images):
        d = os.path.join(folder, f"camera{k}")
        os.makedirs(d, exist_ok=True)
        items = [(f"intrinsic_{i:02d}.png", x) for i, x in enumerate(im["intrinsic"])]
        for i, (on, off) in enumerate(im["laser"]):
            items += [(f"laser_{i:02d}_on.png", on), (f"laser_{i:02d}_off.png", off)]
        items += [(f"rig_{o:g}.png", x) for o, x in im["rig"].items()]
        for name, img in items:
            with atomic_path(os.path.join(d, name)) as tmp:
                cv2.imwrite(tmp, img)


def cmd_calibrate(args):
    from LastWorkbench.core.scanning import calibration as cal
    from LastWorkbench.core.scanning.config import load_config
    if bool(args.simulate) == bool(args.images):
        raise LastWBError("calibrate", "give either --simulate or --images DIR")
    cfg = load_config(args.config)
    if args.simulate and not args.save_images:
        # the scanner session's calibration of the simulator: the same rendering and
        # calibrate() as below, computed once per process and config
        from LastWorkbench.scanner.session import simulated_calibration
        c = simulated_calibration(cfg, args.noise, progress=Progress("render"))
    else:
        if args.simulate:
            from LastWorkbench.core.scanning.render import SimHardware, simulated_calibration_images
            images = simulated_calibration_images(cfg, SimHardware(cfg), noise_sigma=args.noise,
                                                  progress=Progress("render"))
            save_image_dir(args.save_images, images)
        else:
            images = load_image_dir(args.images, cfg)
        c = cal.calibrate(cfg, images, progress=Progress("calibrate"))
    cal.save(c, args.out)
    for u in c.report["cameras"]:
        skipped = u.get("rig_out_of_view_mm") or []
        note = f" (rig out of view at {', '.join(f'{o:+g}' for o in skipped)} mm)" if skipped else ""
        print(f"camera {u['camera']} (unit {u['unit']}): reprojection {u['reprojection_px']:.3f} px "
              f"({u['views']} views), laser plane RMS {u['plane_rms_mm']:.4f} mm, "
              f"rig {u['rig_px']:.3f} px{note}")
    ax = c.report.get("axis")
    if ax:
        print(f"stage axis: scale {ax['scale']:.5f}, residual {ax['rms_mm']:.4f} mm")
    print(f"wrote {args.out}", file=sys.stdout)
    return 0


def register(sub):
    c = sub.add_parser("calibrate", help="calibrate the scanner from chessboard images")
    c.add_argument("--simulate", action="store_true", help="render the simulator's chessboard views")
    c.add_argument("--images", metavar="DIR", help="folder of captured views (cameraK/intrinsic_*.png, "
                                                  "laser_NN_on/off.png, rig_<offset>.png)")
    c.add_argument("--save-images", metavar="DIR", help="with --simulate: also write the views")
    c.add_argument("--noise", type=float, help="simulator image noise sigma (grey levels)")
    c.add_argument("--config", help="scanner config JSON (default resources/scanners/default.json)")
    c.add_argument("--out", required=True, help="calibration JSON to write")
    c.set_defaults(func=cmd_calibrate)
