"""``make demo``: the main job on the embedded default traverse, and where its outputs are.

1. **simulate** the demo traverse (``rovertrack simulate OUT --preset demo``): a 10 m approach to a
   rock in a Mars-Yard-like field, 1024x1024 mast and hazard images with ground truth; a
   traverse already there with the same parameters is reused (about 45 s the first time);
2. **validate** it (``rovertrack validate``) and draw its **contact sheet**;
3. **designate** the target from the panorama's stereo pair as the rover would (models at the
   logged joint angles) and with perfect calibration, against the true target; and how **exact
   pointing** did along the approach;
4. **run** the pipeline on it (``rovertrack run``: designation, approach tracking in the mast
   camera, handoff, base-placement tracking in the body camera, metrics): ``run/demo/frames.csv``,
   ``run/demo/metrics.json``, ``run/demo/overlays/``, ``run/summary.csv``;
5. **report** (``rovertrack report``): ``run/report.html``, one self-contained page;
6. **video** (``rovertrack video``): ``run/demo.mp4``, H.264, mast and body views side by side.

Outputs go to ``out/demo`` (or the folder given). Exit code: 0, or 1 when the traverse does not
validate or the run completed with problems.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from rovertrack import __version__

__all__ = ["main", "run"]


def _stats(x: list[float]) -> dict[str, float]:
    a = np.asarray(x, dtype=np.float64)
    if a.size == 0:
        return {"n": 0}
    return {
        "n": int(a.size),
        "median": float(np.median(a)),
        "p90": float(np.percentile(a, 90)),
        "max": float(a.max()),
    }


def _designation(tr: Any, pointing_sigma_rad: float) -> dict[str, Any]:
    """Designate the target twice: as the rover can (models at the logged joint angles, so the
    head's kinematic pointing error is in the result) and with the true joint angles (a
    perfectly calibrated mast, where only matching error remains)."""
    from rovertrack.pointing import designate, with_joint_uncertainty

    des = tr.designation
    cl, cr = tr.capture(des.frame, "mast_left"), tr.capture(des.frame, "mast_right")
    left_img, right_img = tr.image(cl), tr.image(cr)
    out: dict[str, Any] = {"pixel": des.pixel.tolist()}
    results = {}
    for which, key in (("estimated", "onboard"), ("true", "calibrated")):
        T = cl.T_world_from_rover_est if which == "estimated" else cl.T_world_from_rover_true
        res = designate(
            left_img,
            right_img,
            tr.camera_model(cl, "rover", which=which),
            tr.camera_model(cr, "rover", which=which),
            des.pixel,
            T_world_from_rover=T,
            pose_cov=cl.pose_cov_est if which == "estimated" else None,
        )
        if which == "estimated":  # the head's stated pointing accuracy, as the rover knows it
            res = with_joint_uncertainty(
                res,
                tr.rig,
                "mast_left",
                tr.joints(cl),
                np.eye(2) * pointing_sigma_rad**2,
                T_world_from_rover=T,
            )
        results[key] = res
        entry: dict[str, Any] = {"status": res.status, "reason": res.reason}
        if res.status == "ok":
            err = res.point_world - tr.target_world
            entry.update(
                point_world_m=res.point_world.tolist(),
                error_m=float(np.linalg.norm(err)),
                range_m=res.range_m,
                range_sigma_m=res.range_sigma_m,
                mahalanobis=float(np.sqrt(err @ np.linalg.solve(res.cov_world, err))),
            )
        out[key] = entry
    out["true_world_m"] = tr.target_world.tolist()
    return {"summary": out, "result": results["onboard"]}


def _pointing(tr: Any) -> dict[str, Any]:
    from rovertrack.geometry import apply, invert
    from rovertrack.pointing import point_camera, point_camera_naive

    rig = tr.rig
    w, h = rig.cameras["mast_left"].image_size
    centre = np.array([(w - 1) / 2.0, (h - 1) / 2.0])
    landed: list[float] = []
    exact: list[float] = []
    naive: list[float] = []
    for c in tr.captures:
        if c.camera != "mast_left" or c.stage not in ("approach", "handoff"):
            continue
        if c.target_pixel_true is not None:
            landed.append(float(np.linalg.norm(c.target_pixel_true - centre)))
        # With perfect knowledge (true pose, exact joints), what each method achieves.
        target_rover = apply(invert(c.T_world_from_rover_true), tr.target_world)
        for solve, acc in ((point_camera, exact), (point_camera_naive, naive)):
            res = solve(rig, "mast_left", target_rover)
            if res.status == "ok":
                uv = rig.camera_in("mast_left", joints=res.joints()).project(target_rover)
                acc.append(float(np.linalg.norm(uv - centre)))
    return {
        "target_off_commanded_px": _stats(landed),
        "exact_with_true_pose_px": _stats(exact),
        "naive_with_true_pose_px": _stats(naive),
    }


def run(out_dir: Path, preset: str = "demo", *, quiet: bool = False) -> dict[str, Any]:
    """Run the demo and return its summary (also written to ``out_dir/summary.json``)."""
    from rovertrack.datasets import open_traverse, validate_traverse
    from rovertrack.datasets.images import write_picture
    from rovertrack.evaluation.contact_sheet import contact_sheet
    from rovertrack.evaluation.report import write_report
    from rovertrack.evaluation.video import write_video
    from rovertrack.fileio import atomic_write_text, ensure_dir
    from rovertrack.pipeline import run_batch
    from rovertrack.sim.config import load_config
    from rovertrack.sim.scenario import made_with, simulate

    t0 = time.perf_counter()
    ensure_dir(out_dir, probe=True)
    traverse = out_dir / "traverse"
    cfg = load_config(preset)
    summary: dict[str, Any] = {"rovertrack_version": __version__, "preset": preset}
    if made_with(traverse, cfg):
        summary["simulation"] = {"reused": True}
    else:
        print(f"simulating the {preset} traverse into {traverse} ...", flush=True)
        sim = simulate(cfg, traverse, overwrite=True)
        summary["simulation"] = {"reused": False, "seconds": sim.seconds, "images": sim.captures}
    report = validate_traverse(traverse)
    summary["validate"] = {"ok": report.ok, "problems": [str(p) for p in report.problems]}
    with open_traverse(traverse) as tr:
        sheet = contact_sheet(tr, thumb_px=256)
        write_picture(out_dir / "contact_sheet.png", sheet)
        stops = sorted({c.stop for c in tr.captures})
        summary["traverse"] = {
            "path": str(traverse),
            "captures": len(tr.captures),
            "stops": len(stops),
            "cameras": sorted(tr.rig.cameras),
        }
        des = _designation(tr, cfg.scenario.pointing_sigma_rad)
        summary["designation"] = des["summary"]
        summary["pointing"] = _pointing(tr)
    run_dir = out_dir / "run"
    batch = run_batch([traverse], run_dir, names=["demo"], quiet=quiet, resume=False)
    outcome = batch.outcomes[0]
    video = write_video(run_dir, run_dir / "demo.mp4")
    summary["pipeline"] = {
        "status": outcome.status,
        "error": outcome.error,
        "metrics": outcome.metrics,
        "frames": str(run_dir / "demo" / "frames.csv"),
        "overlays": str(run_dir / "demo" / "overlays"),
        "metrics_json": str(run_dir / "demo" / "metrics.json"),
        "summary_csv": str(batch.summary_csv),
        "report": str(write_report(run_dir)),
        "video": str(video.path),
        "video_frames": video.frames,
    }
    summary["runtime_s"] = time.perf_counter() - t0
    atomic_write_text(out_dir / "summary.json", json.dumps(summary, indent=2) + "\n")
    return summary


def _print(s: dict[str, Any], out_dir: Path) -> None:
    t = s["traverse"]
    print(f"\nrovertrack demo ({s['preset']}): {t['captures']} images over {t['stops']} stops")
    v = s["validate"]
    print(f"validate: {'ok' if v['ok'] else 'PROBLEMS: ' + '; '.join(v['problems'][:3])}")
    d = s["designation"]
    for key, what in (("onboard", "as the rover knows it"), ("calibrated", "perfectly calibrated")):
        e = d[key]
        if e["status"] == "ok":
            print(
                f"designation {what}: range {e['range_m']:.2f} m +- "
                f"{100 * e['range_sigma_m']:.1f} cm, {100 * e['error_m']:.1f} cm from the truth "
                f"({e['mahalanobis']:.1f} sigma)"
            )
        else:
            print(f"designation {what} failed: {e['reason']}")
    off = s["pointing"]["target_off_commanded_px"]
    if off.get("n"):
        print(
            f"exact pointing: the target landed {off['median']:.1f} px (median, max "
            f"{off['max']:.1f}) from the commanded pixel (pose drift, stereo, joint errors)"
        )
    p = s["pipeline"]
    m = p["metrics"]
    if m is None:
        print(f"pipeline FAILED: {p['error']}")
    else:

        def px(x: float | None) -> str:
            return "-" if x is None else f"{x:.2f} px"

        print(
            f"tracking ({m['frames']} images: {m['tracked']} tracked, {m['fallback']} fallback, "
            f"{m['lost']} lost, {m['missing_image']} missing): error median "
            f"{px(m['median_err_px'])}, p95 {px(m['p95_err_px'])}; last mast image "
            f"{px(m['final_err_px'])}; handoff {px(m['handoff_err_px'])}; 3D target "
            + ("-" if m["target_err_m"] is None else f"{100 * m['target_err_m']:.1f} cm")
            + f" from the truth; {m['runtime_s']:.1f} s"
        )
        for prob in m["problems"]:
            print(f"  problem: {prob}")
    print("outputs:")
    print(f"  traverse       {t['path']}")
    print(f"  contact sheet  {out_dir / 'contact_sheet.png'}")
    print(f"  frames         {p['frames']}")
    print(f"  overlays       {p['overlays']}/")
    print(f"  metrics        {p['metrics_json']}")
    print(f"  report         {p['report']}")
    print(f"  video          {p['video']}  ({p['video_frames']} frames)")
    print(f"  summary        {out_dir / 'summary.json'}")


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``python -m rovertrack.demo [OUT_DIR] [--preset NAME]``."""
    parser = argparse.ArgumentParser(prog="python -m rovertrack.demo", description=__doc__)
    parser.add_argument("out_dir", nargs="?", type=Path, default=Path("out/demo"))
    parser.add_argument("--preset", default="demo")
    parser.add_argument("-q", "--quiet", action="store_true", help="no progress lines")
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    summary = run(args.out_dir, args.preset, quiet=args.quiet)
    _print(summary, args.out_dir)
    return 0 if summary["validate"]["ok"] and summary["pipeline"]["status"] == "ok" else 1


if __name__ == "__main__":
    sys.exit(main())
