"""The ``star-twin`` command line.

Every subcommand turns bad input into one line on stderr and exit code 2
(:class:`star_twin.core.errors.UserError`); Ctrl-C exits 130.
"""
from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from star_twin.cli.core import OneLineParser, dispatch
from star_twin.core.errors import UserError
from star_twin.cli.argtypes import duration_arg, float_in, non_negative_int, positive_int


def _floats(a) -> list:
    return [None if not np.isfinite(v) else float(v) for v in np.asarray(a, float)]


# ----------------------------------------------------------------------------- estimate
def cmd_estimate(args) -> int:
    from star_twin.core.config import load_config
    from star_twin.core.imageio import load_gray8
    from star_twin.vision.estimator import ESTIMATORS

    cfg = load_config(args.config)
    est = ESTIMATORS[args.estimator](cfg, subpixel=False if args.integer else
                                     (True if getattr(args, "subpixel", False) else None))
    images = [(path, load_gray8(path, cfg.resolution_px)) for path in args.images]
    for path, img in images:
        e = est.from_image(img)
        row = {"image": str(path), "state_camera": _floats(e.state_camera),
               "state_body": _floats(e.state_body), "edges_found": e.edges_found,
               "edges_total": e.edges_total, "target_locked": e.locked}
        if args.repeat:
            times = []
            for _ in range(args.repeat):
                t0 = time.perf_counter()
                est.from_image(img)
                times.append(time.perf_counter() - t0)
            row["seconds_per_frame"] = float(np.median(times))
        if args.json:
            print(json.dumps(row), flush=True)
        else:
            names = ("x", "y", "z", "roll", "pitch", "yaw")
            if e.locked:
                body = "  ".join(f"{n}={v * 1e3:+.2f}{'mm' if i < 3 else 'mrad'}"
                                 for i, (n, v) in enumerate(zip(names, e.state_body)))
            else:
                body = "TARGET LOST"
            extra = f"  ({row['seconds_per_frame'] * 1e6:.1f} us/frame)" if args.repeat else ""
            print(f"{path}: edges {e.edges_found}/{e.edges_total}  {body}{extra}", flush=True)
    return 0


# -------------------------------------------------------------------------- sensitivity
def cmd_sensitivity(args) -> int:
    from star_twin.core.config import load_config
    from star_twin.vision.estimator import LinearEstimator
    from star_twin.vision.target import EDGE_NAMES

    cfg = load_config(args.config)
    est = LinearEstimator(cfg)
    sc, s = est.scans, est.sens
    rows = [{"edge": EDGE_NAMES[sc.edge[i]], "axis": "u" if sc.is_u[i] else "v",
             "nominal_px": float(sc.nominal_px[i]), "point_camera_m": _floats(sc.point_n[i]),
             "H": _floats(s.H[i])} for i in range(sc.n)]
    out = {"rows": rows, "H_pinv": s.H_pinv.tolist(), "M": s.M.tolist(),
           "singular_values": _floats(s.singular_values), "condition_number": s.condition_number}
    if args.json:
        print(json.dumps(out))
    else:
        print(f"N = {sc.n} scans; singular values of H: "
              + ", ".join(f"{v:.1f}" for v in s.singular_values)
              + f"; condition number (translation scaled by range) {s.condition_number:.1f}")
    return 0


# ---------------------------------------------------------------------------------- run
def _load_common(config=None, gains=None):
    """The flight configuration and gain file (defaults: config/flight.toml, config/gains.toml)."""
    from star_twin.core.config import load_config
    from star_twin.control.gains import load_gains

    return load_config(config), load_gains(gains)


def cmd_run(args) -> int:
    from star_twin.session.runner import run_sim
    from star_twin.session.scenario import load_scenario

    cfg, gains = _load_common(args.config, args.gains)
    sc = load_scenario(args.scenario)
    res = run_sim(sc, cfg, gains, args.out, args.duration, rrd=not args.no_rrd,
                  image_every=args.image_every, force=args.force)
    m = res.metrics
    print(f"{sc.name}: lock lost {m['lock_lost']}x, thrust saturation {m['thrust_saturation_frac']:.1%}, "
          f"real-time factor {m['real_time_factor']:.1f}x")
    for d, v in m["dof"].items():
        st = v["settling_time_s"]
        fmt = lambda x: "-" if x is None else f"{x:.2e}"  # noqa: E731
        print(f"  {d:5s} settling {'-' if st is None else f'{st:5.1f} s'}  noise_pp {fmt(v['noise_pp'])}"
              f"  rms_error {fmt(v['rms_error'])}")
    print(f"wrote {res.out_dir}/: log.csv metrics.json " + " ".join(p.name for p in res.plots)
          + ("" if args.no_rrd else " run.rrd"))
    return 0


# ------------------------------------------------------------------------------- render
def cmd_render(args) -> int:
    from star_twin.core.config import load_config
    from star_twin.core.imageio import save_gray8
    from star_twin.twin.devices import SimCamera
    from star_twin.twin.params import PlantParams
    from star_twin.twin.plant import Twin

    from pathlib import Path

    out = Path(args.out)
    if out.suffix.lower() not in (".png", ".npy"):
        raise UserError(f"--out {args.out}: allowed: a file path ending in .png (or .npy)")
    if out.is_dir() or (out.exists() and not out.is_file()):
        raise UserError(f"--out {args.out}: is a folder or not a regular file; allowed: a .png "
                        "(or .npy) file path")
    cfg = load_config(args.config)
    params = PlantParams(video_noise_std=args.noise)
    twin = Twin(cfg, params, seed=args.seed)
    x_b = np.array(args.state_body, float)
    if not np.all(np.isfinite(x_b)) or np.any(np.abs(x_b) > 0.5):
        raise UserError(f"--state-body {args.state_body}: allowed: six finite numbers within +-0.5 (m, rad)")
    twin.set_body_state(x_b)
    cam = SimCamera(twin)
    img = cam.render_gray()
    cam.close()
    save_gray8(args.out, img)
    print(f"wrote {args.out} ({img.shape[1]}x{img.shape[0]}, 8-bit) at body offset {x_b.tolist()}")
    return 0


# ------------------------------------------------------------------------------- replay
def cmd_replay(args) -> int:
    from star_twin.recording.replay import replay

    return replay(args.file)


# --------------------------------------------------------------------------------- demo
def cmd_demo(args) -> int:
    """The main job: fly x_step in the twin and say where the plots are."""
    from star_twin.session.runner import run_sim
    from star_twin.session.scenario import load_scenario

    cfg, gains = _load_common()
    res = run_sim(load_scenario("x_step"), cfg, gains, args.out, force=args.force)
    m = res.metrics["dof"]["x"]
    st = "never" if m["settling_time_s"] is None else f"{m['settling_time_s']:.1f} s"
    noise = "-" if m["noise_pp"] is None else f"{m['noise_pp'] * 1e3:.2f} mm"
    print(f"x_step: X settled in {st}; X measurement noise {noise} peak-to-peak")
    print(f"plots: {res.out_dir / 'response.png'} and {res.out_dir / 'thrust.png'}")
    print(f"log: {res.out_dir / 'log.csv'}, metrics: {res.out_dir / 'metrics.json'}, "
          f"recording: {res.out_dir / 'run.rrd'} (star-twin replay {res.out_dir / 'run.rrd'})")
    return 0


# ---------------------------------------------------------------------------- parser
def build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="star-twin", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND", parser_class=OneLineParser)

    e = sub.add_parser("estimate", help="estimate the pose from target images")
    e.add_argument("images", nargs="+", metavar="IMAGE", help="8-bit PNG or uint8 .npy")
    e.add_argument("--config", help="flight configuration TOML (default config/flight.toml)")
    e.add_argument("--json", action="store_true", help="one JSON object per image")
    e.add_argument("--repeat", type=positive_int, default=0, metavar="N",
                   help="also time the estimate (median of N repeats)")
    e.add_argument("--estimator", choices=("linear", "direct", "tracking"), default="linear",
                   help="linear: M = T H+ (eq. 2.23); direct: appendix A; tracking: chapter 5 "
                        "(acquires on the first image, then tracks image to image)")
    px = e.add_mutually_exclusive_group()
    px.add_argument("--integer", action="store_true",
                    help="thesis integer edges, binary search (the default of config/flight.toml)")
    px.add_argument("--subpixel", action="store_true", help="sub-pixel edges (interpolated crossing)")
    e.set_defaults(func=cmd_estimate)

    s = sub.add_parser("sensitivity", help="print H, H+, M of the configuration")
    s.add_argument("--config")
    s.add_argument("--json", action="store_true")
    s.set_defaults(func=cmd_sensitivity)

    r = sub.add_parser("run", help="fly a scenario in the twin (lockstep)")
    r.add_argument("scenario", metavar="SCENARIO", help="scenario name (scenarios/) or .toml path")
    r.add_argument("--out", help="run folder (default runs/<scenario>-<timestamp>/)")
    r.add_argument("--gains", help="gain file (default config/gains.toml)")
    r.add_argument("--config", help="flight configuration (default config/flight.toml)")
    r.add_argument("--duration", type=duration_arg, metavar="S",
                   help="override the length, s (one control period to 3600)")
    r.add_argument("--no-rrd", action="store_true", help="do not write run.rrd")
    r.add_argument("--force", action="store_true",
                   help="replace the run already in --out (else that is refused)")
    r.add_argument("--image-every", type=positive_int, default=5, metavar="N",
                   help="record every N-th camera image in run.rrd (default 5)")
    r.set_defaults(func=cmd_run)

    rd = sub.add_parser("render", help="the twin's camera image at a body offset")
    rd.add_argument("--state-body", nargs=6, type=float, default=[0.0] * 6,
                    metavar=("X", "Y", "Z", "ROLL", "PITCH", "YAW"), help="m and rad")
    rd.add_argument("--config")
    rd.add_argument("--noise", type=float_in(0.0, 100.0, " grey levels"), default=0.0,
                    help="video noise std, grey levels (0..100)")
    rd.add_argument("--seed", type=non_negative_int, default=0)
    rd.add_argument("--out", required=True, metavar="FILE.png")
    rd.set_defaults(func=cmd_render)

    rp = sub.add_parser("replay", help="open a run.rrd in the rerun viewer")
    rp.add_argument("file", metavar="FILE.rrd")
    rp.set_defaults(func=cmd_replay)

    from star_twin.cli.campaign import add_errormap_parser, add_sweep_parser
    from star_twin.cli.compare import add_compare_parser
    from star_twin.cli.hil import add_bench_parser, add_hil_parser
    from star_twin.cli.validate import add_validate_parser

    add_validate_parser(sub)
    add_compare_parser(sub)
    add_bench_parser(sub)
    add_hil_parser(sub)
    add_sweep_parser(sub)
    add_errormap_parser(sub)

    d = sub.add_parser("demo", help="the main job: fly the X-step scenario and show the plots")
    d.add_argument("--out", help="output folder")
    d.add_argument("--force", action="store_true", help="replace the run already in --out")
    d.set_defaults(func=cmd_demo)
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as e:                 # --help, or a one-line usage error (code 2)
        return int(e.code or 0)
    return dispatch(args)


if __name__ == "__main__":
    sys.exit(main())
