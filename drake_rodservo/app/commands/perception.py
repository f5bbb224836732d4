"""``rodservo extract`` and ``colors``: the servo's perception on images and videos."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from drake_rodservo.app.commands.common import (
    number,
    positive_int,
    save_image,
)
from drake_rodservo.config.build import load_scenario
from drake_rodservo.io.outputs import (
    OutputError,
    check_output_file,
    marked,
    write_text,
)

MAX_IMAGE_BYTES = 200_000_000


MAX_PRIOR_BYTES = 10_000_000


def _hsv_triple(values, flag: str):
    if values is None:
        return None
    h, s, v = values
    if not (0 <= h <= 180 and 0 <= s <= 255 and 0 <= v <= 255):
        raise OutputError(f"{flag}: H must lie in [0, 180], S and V in [0, 255], got {values}")
    return tuple(values)


def cmd_extract(args) -> int:
    """The servo's own perception and features (the scenario's settings) on an image file."""
    from drake_rodservo.app import video
    from drake_rodservo.config.build import feature_basis, perception_params, validate
    from drake_rodservo.core.features import reconstruct
    from drake_rodservo.core.perception import PerceptionError, rod_colors, view_check
    from drake_rodservo.core.servo import observe

    inputs = [args.image, args.scenario, args.prior]
    if args.prior is not None:  # a missing prior is an error before any work
        _check_input_file(args.prior, "--prior", OutputError, MAX_PRIOR_BYTES)
    check_output_file(args.out, "--out", inputs=inputs, force=args.force)
    stream = video.is_stream(args.image)
    if args.overlay is not None:
        check_output_file(args.overlay, "--overlay", inputs=[*inputs, args.out], force=args.force,
                          image=not stream)  # fmt: skip
        if stream and args.overlay.suffix.lower() not in video.VIDEO_SUFFIXES:
            raise OutputError(f"--overlay {args.overlay}: a video's overlay is a video; use "
                              f"one of {', '.join(video.VIDEO_SUFFIXES)}")  # fmt: skip
    if stream:
        if not args.image.exists():
            raise PerceptionError(f"video {args.image}: no such file")
        rgb = next(video.frames(args.image))[1]
    else:
        rgb = _read_image(args.image)
    s = load_scenario(args.scenario)
    if args.basis is not None:
        s.features.basis = args.basis
    if args.order is not None:
        s.features.order = args.order
    if args.points is not None:
        s.perception.num_points = args.points
    lower = _hsv_triple(args.hsv_lower, "--hsv-lower")
    upper = _hsv_triple(args.hsv_upper, "--hsv-upper")
    colors = None
    if args.color == "auto":
        if args.start is None:
            raise OutputError("--color auto: needs --start U V, a pixel on the rod at its held "
                              "end, to learn the rod's colour from")  # fmt: skip
        if lower or upper:
            raise OutputError("--color auto: learns the thresholds; give no --hsv-lower/upper")
        colors = rod_colors(rgb, args.start)
        lower, upper = colors.lower, colors.upper
        s.perception.closing_kernel = colors.closing_kernel
    s.perception.rod_hsv_lower = list(lower or s.perception.rod_hsv_lower)
    s.perception.rod_hsv_upper = list(upper or s.perception.rod_hsv_upper)
    validate(s)  # the overrides are scenario values: same checks, same messages
    params = perception_params(s.perception)
    basis = feature_basis(s.features)
    if stream:
        prior = None if args.prior is None else _prior_features(args.prior, basis)
        counts = video.extract_stream(args.image, params, basis, args.out, args.overlay,
                                      args.start, args.length, prior=prior)  # fmt: skip
        skipped = counts["frames"] - counts["valid"]
        print(f"wrote {args.out}: {counts['frames']} frames, {counts['valid']} with the rod"
              + (f", {skipped} without (reported, skipped)" if skipped else ""))  # fmt: skip
        return 0
    prior = None if args.prior is None else _prior_features(args.prior, basis)
    obs = observe(rgb, params, basis, prior, length_px=args.length, start=args.start)
    if not obs.valid:
        raise PerceptionError(obs.message)
    c = obs.extraction
    coverage = obs.visible_fraction if c.coverage_known else None
    if args.length is not None:
        coverage = min(c.length_px / args.length, 1.0)
    check = view_check(rgb, params, c.path)  # cut by the image's edge, or crossing itself
    if not check.complete and coverage is not None and coverage >= 1.0:
        coverage = None  # not all of it is there: a measured 1 would claim the whole rod
    record = {
        "image": str(args.image),
        "basis": basis.name,
        "order": basis.order,
        "centerline": obs.centerline.tolist(),
        "rho": obs.rho.tolist(),
        "marker": None if c.marker is None else c.marker.tolist(),
        "features": obs.features.tolist(),
        "reconstruction_error_px": obs.residual,
        "dropped_px": c.dropped_px,
        # of the rod's length, when that is known (a prior, or --length); else null
        "visible_fraction": coverage,
        "length_found_px": c.length_px,
        "pieces": c.pieces,
        "rod_hsv_lower": list(s.perception.rod_hsv_lower),
        "rod_hsv_upper": list(s.perception.rod_hsv_upper),
        "completed_with_prior": obs.guided,
        "note": "; ".join([m for m in (obs.message, *check.notes()) if m]),
        "complete": check.complete and not c.partial,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    write_text(args.out, json.dumps(marked(record), indent=2))
    if args.overlay is not None:
        curve = reconstruct(obs.features, np.linspace(0.0, 1.0, 4 * len(obs.rho)), basis)
        save_image(args.overlay, video.draw_overlay(rgb, obs, curve))
    dropped = f", {c.dropped_px} rod-coloured px dropped" if c.dropped_px else ""
    partial = f"; {obs.message}" if c.partial else ""
    partial += "".join(f"; {note}" for note in check.notes())
    if coverage is None:
        partial += (f"; {c.length_px:.0f} px of rod found, coverage unknown (give --length or "
                    "--prior to measure it)")  # fmt: skip
    else:
        partial += f"; {100 * coverage:.0f} % of the rod's length found"
    learned = (
        "" if colors is None else (f"; rod colour learned at {args.start}: {_colors_yaml(colors)}")
    )
    print(
        f"wrote {args.out}: {len(obs.centerline)} points, "
        f"reconstruction error {obs.residual:.3f} px{dropped}{partial}{learned}"
    )
    return 0


def _read_image(path: Path) -> np.ndarray:
    """An image file as RGB uint8, or PerceptionError saying why not."""
    import cv2

    from drake_rodservo.core.perception import PerceptionError

    _check_input_file(path, "image", PerceptionError, MAX_IMAGE_BYTES)
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise PerceptionError(f"image {path}: not an image OpenCV can read")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def cmd_colors(args) -> int:
    """Suggest the rod's HSV thresholds from an image: the region grown from a rod pixel."""
    import cv2

    from drake_rodservo.core.perception import rod_colors

    if args.overlay is not None:
        check_output_file(args.overlay, "--overlay", inputs=[args.image], image=True,
                          force=args.force)  # fmt: skip
    rgb = _read_image(args.image)
    colors = rod_colors(rgb, args.at)
    if args.overlay is not None:
        shown = rgb.copy()
        shown[colors.region > 0] = (255, 0, 255)
        cv2.circle(shown, tuple(int(round(x)) for x in args.at), 6, (0, 255, 0), 2)
        save_image(args.overlay, shown)
    area = int(np.count_nonzero(colors.region))
    print(f"# rod colour at {args.at}: HSV {list(colors.seed_hsv)}, grown over {area} px; "
          "paste into a scenario:")  # fmt: skip
    print(_colors_yaml(colors))
    return 0


def _colors_yaml(colors) -> str:
    """The perception keys of learned colours, as one line of scenario YAML."""
    return (f"perception: {{rod_hsv_lower: {list(colors.lower)}, rod_hsv_upper: "
            f"{list(colors.upper)}, closing_kernel: {colors.closing_kernel}}}")  # fmt: skip


def _check_input_file(path: Path, what: str, error, max_bytes: int) -> None:
    """An input that is a regular file of at most max_bytes, or `error` saying what it is."""
    path = Path(path)
    if not path.exists():
        raise error(f"{what} {path}: no such file")
    if path.is_dir():
        raise error(f"{what} {path}: is a folder, not a file")
    if not path.is_file():
        raise error(f"{what} {path}: is not a regular file (a device or a pipe?)")
    size = path.stat().st_size
    if size == 0:
        raise error(f"{what} {path}: is empty")
    if size > max_bytes:
        raise error(f"{what} {path}: {size} bytes, more than the {max_bytes} allowed")


def _prior_features(path: Path, basis) -> np.ndarray:
    """The features of a previous `rodservo extract` output (same basis and order)."""
    _check_input_file(path, "--prior", OutputError, MAX_PRIOR_BYTES)
    try:
        data = json.loads(path.read_text())
        features = np.array(data["features"], dtype=float)
        same = data["basis"] == basis.name and data["order"] == basis.order
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise OutputError(f"--prior {path}: not the JSON of `rodservo extract` ({e})") from e
    if not same or features.shape != (basis.size,) or not np.all(np.isfinite(features)):
        raise OutputError(
            f"--prior {path}: features of {data['basis']} order {data['order']}, not the "
            f"{basis.name} order {basis.order} of this extraction"
        )
    return features


def register(sub) -> None:
    """Add this module's commands to the `rodservo` subparsers."""
    ex = sub.add_parser("extract", help="centerline and features of a rod in an image or a video")
    ex.add_argument("image", type=Path,
                    help="image file (PNG, JPEG, ...), or a video (AVI, MP4, ...) or a folder "
                    "of frames: then --out gets one JSON line a frame")  # fmt: skip
    ex.add_argument("--points", type=positive_int, default=None,
                    help="number of centerline points N (default: the scenario's)")  # fmt: skip
    ex.add_argument("--basis", default=None,
                    choices=["bspline", "polynomial", "bezier", "nurbs", "sinusoidal"],
                    help="feature basis (default: the scenario's)")  # fmt: skip
    ex.add_argument("--order", type=positive_int, default=None,
                    help="fitting order n (default: the scenario's)")  # fmt: skip
    ex.add_argument("--scenario", type=Path, default=None,
                    help="scenario whose perception and features settings to use")  # fmt: skip
    ex.add_argument("--start", nargs=2, type=number("any", -1e5, 1e5), metavar=("U", "V"),
                    default=None,
                    help="start the centerline at the rod end nearest this pixel "
                    "(default: nearest the red marker)")  # fmt: skip
    ex.add_argument("--hsv-lower", nargs=3, type=int, metavar=("H", "S", "V"), default=None,
                    help="lower HSV bound of the rod colour (OpenCV units)")  # fmt: skip
    ex.add_argument("--hsv-upper", nargs=3, type=int, metavar=("H", "S", "V"), default=None)
    ex.add_argument("--color", choices=["fixed", "auto"], default="fixed",
                    help="auto: learn the rod's HSV thresholds from the image at --start "
                    "(a pixel on the rod); fixed: the scenario's or --hsv-lower/upper")  # fmt: skip
    ex.add_argument("--length", type=number("positive", 1.0, 1e5), default=None,
                    help="the rod's length in the image (px), if known: the coverage is "
                    "measured against it")  # fmt: skip
    ex.add_argument("--out", type=Path, required=True, help="output JSON file")
    ex.add_argument("--overlay", type=Path, default=None, help="save a drawing of what was found")
    ex.add_argument(
        "--prior",
        type=Path,
        default=None,
        help="the JSON `rodservo extract` wrote for the previous frame: a partial view is "
        "placed along its curve and completed with its features",
    )
    ex.add_argument("--force", action="store_true",
                    help="replace existing output files that rodservo did not write")  # fmt: skip
    ex.set_defaults(func=cmd_extract)

    co = sub.add_parser("colors", help="suggest the rod's HSV thresholds from an image")
    co.add_argument("image", type=Path, help="image file (PNG, JPEG, ...)")
    co.add_argument("--at", nargs=2, type=number("any", 0.0, 1e5), metavar=("U", "V"),
                    required=True, help="a pixel on the rod")  # fmt: skip
    co.add_argument("--overlay", type=Path, default=None,
                    help="save the image with the region found drawn over it")  # fmt: skip
    co.add_argument("--force", action="store_true",
                    help="replace existing output files that rodservo did not write")  # fmt: skip
    co.set_defaults(func=cmd_colors)
