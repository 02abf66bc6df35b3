"""``make demo``: run what exists of the pipeline on the embedded default rover.

The traverse simulator, tracker and handoff are not built yet, so this runs the stages that
exist, on the default rover (:func:`rovertrack.sim.rover.default_rig`), and prints what it
computed; nothing is made up:

1. build the cameras (CAHVOR mast Navcams, CAHVORE fish-eye Hazcams), expressed in the rover
   frame with the mast aimed (naively: as if the cameras sat on the pan/tilt axes) at a target
   on the ground 10 m ahead;
2. write each model as a ``.cahvor`` / ``.cahvore`` file, read it back and check that it
   projects identically;
3. rectify the mast pair;
4. project the target into both mast images, triangulate it back, and give its range
   uncertainty for a 0.3 px matching error;
5. project the target into the front Hazcams (the geometric handoff a later stage refines).

Outputs go to ``out/demo`` (or the folder given): the camera files and ``summary.json``.
"""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from rovertrack import __version__

TARGET_ROVER = np.array([10.0, 0.6, 0.0])  # metres, rover frame (x fwd, y right, z down)
MATCH_SIGMA_PX = 0.3


def _naive_aim(rig: Any, target: np.ndarray) -> dict[str, float]:
    """Pan/tilt that aim the head's axes (not the offset camera) at ``target``."""
    T_rover_from_pan0 = rig.graph.transform("rover", "pan", joints={"pan": 0.0})
    d = target - T_rover_from_pan0[:3, 3]
    pan = math.atan2(d[1], d[0])
    T_rover_from_tilt0 = rig.graph.transform("rover", "tilt", joints={"pan": pan, "tilt": 0.0})
    d = target - T_rover_from_tilt0[:3, 3]
    tilt = math.atan2(-d[2], math.hypot(d[0], d[1]))  # positive tilt looks up; z is down
    return {"pan": pan, "tilt": tilt}


def run(out_dir: Path) -> dict[str, Any]:
    """Run the demo and return its summary (also written to ``out_dir/summary.json``)."""
    from rovertrack.calib.io import read_camera_model, write_camera_model
    from rovertrack.calib.stereo import rectify_pair, triangulate
    from rovertrack.fileio import atomic_write_text
    from rovertrack.sim.rover import HAZ_CAMERAS, MAST_CAMERAS, default_rig

    t0 = time.perf_counter()
    cam_dir = out_dir / "cameras"
    cam_dir.mkdir(parents=True, exist_ok=True)
    rig = default_rig()
    joints = _naive_aim(rig, TARGET_ROVER)
    cams = {name: rig.camera_in(name, "rover", joints) for name in rig.cameras}

    summary: dict[str, Any] = {
        "rovertrack_version": __version__,
        "target_rover_m": TARGET_ROVER.tolist(),
        "mast_joints_rad": joints,
        "cameras": {},
    }
    rng = np.random.default_rng(0)
    for name, cam in cams.items():
        path = cam_dir / f"{name}.{cam.kind.lower()}"
        write_camera_model(cam, path)
        back = read_camera_model(path)
        px = np.column_stack(
            [rng.uniform(0, cam.width - 1, 1000), rng.uniform(0, cam.height - 1, 1000)]
        )
        o, d = cam.unproject(px)
        pts = o + 5.0 * d
        diff = float(np.nanmax(np.abs(back.project(pts) - cam.project(pts))))
        hfov, vfov = cam.field_of_view()
        summary["cameras"][name] = {
            "file": str(path),
            "type": cam.kind,
            "size_px": [cam.width, cam.height],
            "fov_deg": [math.degrees(hfov), math.degrees(vfov)],
            "file_round_trip_max_px": diff,
        }

    left, right = cams[MAST_CAMERAS[0]], cams[MAST_CAMERAS[1]]
    pair = rectify_pair(left, right)
    map_x, _ = pair.remap_tables("left")
    summary["mast_rectification"] = {
        "baseline_m": pair.baseline_m,
        "focal_px": pair.focal_px,
        "valid_fraction": float(np.isfinite(map_x).mean()),
    }

    uv_l = left.project(TARGET_ROVER)
    uv_r = right.project(TARGET_ROVER)
    tri = triangulate(left, right, uv_l[None], uv_r[None], sigma_px=MATCH_SIGMA_PX)
    summary["designation"] = {
        "pixel_left": uv_l.tolist(),
        "pixel_right": uv_r.tolist(),
        "offset_from_image_centre_px": float(
            np.hypot(uv_l[0] - (left.width - 1) / 2, uv_l[1] - (left.height - 1) / 2)
        ),
        "triangulated_rover_m": tri.points[0].tolist(),
        "triangulation_error_m": float(np.linalg.norm(tri.points[0] - TARGET_ROVER)),
        "range_m": float(tri.range_m[0]),
        "range_sigma_m": float(tri.range_sigma_m[0]),
        "match_sigma_px": MATCH_SIGMA_PX,
    }
    summary["hazcam_projection"] = {
        name: (lambda uv: None if np.isnan(uv).any() else uv.tolist())(
            cams[name].project(TARGET_ROVER)
        )
        for name in HAZ_CAMERAS
    }
    summary["runtime_s"] = time.perf_counter() - t0
    atomic_write_text(out_dir / "summary.json", json.dumps(summary, indent=2) + "\n")
    return summary


def _print(summary: dict[str, Any], out_dir: Path) -> None:
    print("rovertrack demo: the stages that exist, on the default simulated rover\n")
    print(f"{'camera':<20} {'model':<8} {'size':>10} {'fov (deg)':>16} {'file round trip':>16}")
    for name, c in summary["cameras"].items():
        fov = f"{c['fov_deg'][0]:.1f} x {c['fov_deg'][1]:.1f}"
        size = f"{c['size_px'][0]}x{c['size_px'][1]}"
        trip = c["file_round_trip_max_px"]
        print(f"{name:<20} {c['type']:<8} {size:>10} {fov:>16} {trip:>13.1e} px")
    j = summary["mast_joints_rad"]
    r = summary["mast_rectification"]
    d = summary["designation"]
    print(
        f"\nmast aimed naively at the target: pan {math.degrees(j['pan']):.2f} deg, "
        f"tilt {math.degrees(j['tilt']):.2f} deg; the target lands "
        f"{d['offset_from_image_centre_px']:.1f} px from the image centre "
        "(exact pointing comes with the pointing stage)"
    )
    print(
        f"mast rectification: baseline {r['baseline_m']:.3f} m, focal {r['focal_px']:.1f} px, "
        f"{100 * r['valid_fraction']:.1f}% of rectified pixels have data"
    )
    print(
        f"target at {summary['target_rover_m']} m (rover frame): left pixel "
        f"({d['pixel_left'][0]:.2f}, {d['pixel_left'][1]:.2f}), right pixel "
        f"({d['pixel_right'][0]:.2f}, {d['pixel_right'][1]:.2f})"
    )
    print(
        f"triangulated back to within {d['triangulation_error_m']:.1e} m; range "
        f"{d['range_m']:.3f} m +- {100 * d['range_sigma_m']:.1f} cm (1 sigma) for "
        f"{d['match_sigma_px']} px matching error"
    )
    for name, uv in summary["hazcam_projection"].items():
        where = "not visible" if uv is None else f"({uv[0]:.1f}, {uv[1]:.1f})"
        print(f"target in {name}: {where}")
    print(
        "\nnot built yet: traverse simulator, tracking, handoff, overlays, metrics, report, video"
    )
    print(f"outputs: {out_dir}/cameras/*.cahvor[e], {out_dir}/summary.json")


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``python -m rovertrack.demo [OUT_DIR]``."""
    args = sys.argv[1:] if argv is None else argv
    out_dir = Path(args[0]) if args else Path("out/demo")
    summary = run(out_dir)
    _print(summary, out_dir)
    return 0


if __name__ == "__main__":
    sys.exit(main())
