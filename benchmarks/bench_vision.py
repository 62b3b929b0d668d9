"""Vision benchmark: detection rate, false positives, world-position error, latency, renderer speed.

``.venv/bin/python -m benchmarks.bench_vision [--frames N] [--fp-frames M] [--seed S] [--no-reference]``

* Detection: per altitude 1, 2, 3, 4 m, ``N`` frames per scenario target (both scenarios, ceiling
  raised to 6 m so that 4 m fits; pillars keep their height), random pose with tilt <= 15 deg, any
  yaw, the tag and its white margin fully in view and unoccluded, exposure 0.7 .. 1.3.
* World position: tag fix from a *noisy* pose (flight-like: sigma 0.05 m in x, y, 2 deg yaw,
  0.5 deg roll/pitch, 0.02 m altitude) and from the exact pose; medians of the horizontal error.
* False positives: ``M`` tag-free frames (targets removed) of both scenarios' floors from random
  poses in free space (0.5 .. 2.8 m, tilt <= 15 deg), every 36h11 id accepted.
* Latency: ms per 640x480 frame, single thread (``cv2.setNumThreads(1)``), over every frame above;
  the reference is pupil-apriltags (apriltag3, tag36h11, nthreads 1, quad_decimate 2,
  refine_edges 1, decode_sharpening 0.25) on the same frames in the same run, if importable
  (``pip install .[bench]``).
* Renderer: frames per second of :class:`sitl_harness.camera.CameraRenderer` on the same poses.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import time
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np

from companion.vision import Pose, TagDetector, tag_world_position
from companion.world import KnownMap, Scenario, load_scenario
from sitl_harness.camera import CameraModel, CameraRenderer, random_pose_seeing

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = [ROOT / "scenarios" / "scenario_one.toml", ROOT / "scenarios" / "scenario_two.toml"]
ALTITUDES_M = (1.0, 2.0, 3.0, 4.0)
POSE_SIGMA = {"xy_m": 0.05, "yaw_rad": math.radians(2.0), "tilt_rad": math.radians(0.5), "z_m": 0.02}


def _reference() -> Callable[[np.ndarray], list[int]] | None:
    try:
        import pupil_apriltags
    except ImportError:
        return None
    det = pupil_apriltags.Detector(families="tag36h11", nthreads=1, quad_decimate=2.0, quad_sigma=0.0,
                                   refine_edges=1, decode_sharpening=0.25)

    def detect(img: np.ndarray) -> list[int]:
        return [int(d.tag_id) for d in det.detect(img) if d.hamming <= 2]

    return detect


def _render(renderer: CameraRenderer, pose: Pose, exposure: float) -> tuple[np.ndarray, float]:
    """Frame and render time, ms."""
    t0 = time.perf_counter()
    img = renderer.render(pose.position_m, pose.roll_rad, pose.pitch_rad, pose.yaw_rad, exposure)
    return img, (time.perf_counter() - t0) * 1e3


def _detect(fn: Callable[[np.ndarray], list[int]], img: np.ndarray) -> tuple[list[int], float]:
    """Detected ids and detection time, ms."""
    t0 = time.perf_counter()
    ids = fn(img)
    return ids, (time.perf_counter() - t0) * 1e3


def _free_pose(scenario: Scenario, known_map: KnownMap, rng: np.random.Generator) -> Pose:
    hall = scenario.hall
    tilt = math.radians(15.0)
    while True:
        x = rng.uniform(hall.x_min_m + 0.3, hall.x_max_m - 0.3)
        y = rng.uniform(hall.y_min_m + 0.3, hall.y_max_m - 0.3)
        z = rng.uniform(0.5, min(2.8, hall.ceiling_m - 0.2))
        if known_map.clearance_m(x, y, z) < 0.25:
            continue
        roll, pitch = rng.uniform(-tilt, tilt, size=2)
        if math.hypot(roll, pitch) <= tilt:
            return Pose(x, y, z, float(roll), float(pitch), float(rng.uniform(-math.pi, math.pi)))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=200, help="detection frames per altitude and target")
    ap.add_argument("--fp-frames", type=int, default=10_000, help="tag-free frames for false positives")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-reference", action="store_true", help="skip pupil-apriltags")
    args = ap.parse_args(argv)
    cv2.setNumThreads(1)
    rng = np.random.default_rng(args.seed)
    ref = None if args.no_reference else _reference()
    model = CameraModel()
    cv_ms: list[float] = []
    ref_ms: list[float] = []
    render_ms: list[float] = []
    hits = {h: [0, 0, 0] for h in ALTITUDES_M}  # cv hits, reference hits, frames
    err_noisy: list[float] = []
    err_exact: list[float] = []
    sig: list[float] = []

    print(f"detection: {args.frames} frames per altitude per target, 2 scenarios x 2 targets, tilt <= 15 deg")
    for path in SCENARIOS:
        base = load_scenario(path)
        tall = dataclasses.replace(base, hall=dataclasses.replace(base.hall, ceiling_m=6.0))
        km = KnownMap(tall)
        renderer = CameraRenderer(tall, km, model, seed=args.seed + 1)
        intr = renderer.intrinsics
        for target in tall.targets.values():
            det = TagDetector({target.tag_id})
            for h in ALTITUDES_M:
                for _ in range(args.frames):
                    pose = random_pose_seeing(renderer, target, h, rng)
                    img, t_r = _render(renderer, pose, float(rng.uniform(0.7, 1.3)))
                    render_ms.append(t_r)
                    t0 = time.perf_counter()
                    found = det.detect(img)
                    cv_ms.append((time.perf_counter() - t0) * 1e3)
                    hits[h][2] += 1
                    if any(d.tag_id == target.tag_id for d in found):
                        hits[h][0] += 1
                        d = next(d for d in found if d.tag_id == target.tag_id)
                        exact = tag_world_position(d, pose, intr)
                        noisy_pose = Pose(
                            pose.x_m + rng.normal(0, POSE_SIGMA["xy_m"]), pose.y_m + rng.normal(0, POSE_SIGMA["xy_m"]),
                            pose.z_m + rng.normal(0, POSE_SIGMA["z_m"]),
                            pose.roll_rad + rng.normal(0, POSE_SIGMA["tilt_rad"]),
                            pose.pitch_rad + rng.normal(0, POSE_SIGMA["tilt_rad"]),
                            pose.yaw_rad + rng.normal(0, POSE_SIGMA["yaw_rad"]),
                        )
                        cov = np.diag([POSE_SIGMA["xy_m"] ** 2, POSE_SIGMA["xy_m"] ** 2, POSE_SIGMA["yaw_rad"] ** 2])
                        noisy = tag_world_position(d, noisy_pose, intr, cov, sigma_z_m=POSE_SIGMA["z_m"],
                                                   sigma_tilt_rad=POSE_SIGMA["tilt_rad"])
                        truth = np.array([target.x_m, target.y_m])
                        if exact is not None and noisy is not None:
                            err_exact.append(float(np.linalg.norm(exact.xy_m - truth)))
                            err_noisy.append(float(np.linalg.norm(noisy.xy_m - truth)))
                            sig.append(noisy.sigma_m)
                    if ref is not None:
                        ids, t_ref = _detect(ref, img)
                        ref_ms.append(t_ref)
                        hits[h][1] += target.tag_id in ids
        print(f"  {tall.name}: done")

    print(f"false positives: {args.fp_frames} tag-free frames over both scenarios' floors")
    fp_cv = fp_ref = 0
    det_all = TagDetector(range(587))
    per = [args.fp_frames - args.fp_frames // 2, args.fp_frames // 2]
    for path, n in zip(SCENARIOS, per, strict=True):
        sc = dataclasses.replace(load_scenario(path), targets={})
        km = KnownMap(sc)
        renderer = CameraRenderer(sc, km, model, seed=args.seed + 2)
        for _ in range(n):
            pose = _free_pose(sc, km, rng)
            img, t_r = _render(renderer, pose, float(rng.uniform(0.7, 1.3)))
            render_ms.append(t_r)
            t0 = time.perf_counter()
            found = det_all.detect(img)
            cv_ms.append((time.perf_counter() - t0) * 1e3)
            fp_cv += len(found)
            if ref is not None:
                ids, t_ref = _detect(ref, img)
                ref_ms.append(t_ref)
                fp_ref += len(ids)

    # ------------------------------------------------------------------ report
    def ok(flag: bool) -> str:
        return "ok  " if flag else "MISS"

    print("\nresults (640x480, HFOV 70 deg, tag 0.3 m, one thread)")
    print(f"{'':4}{'figure':44}{'measured':>22}  {'goal':<28}")
    all_rate_ok = True
    for h in ALTITUDES_M:
        c, r, n = hits[h]
        rate, rref = c / n, (r / n if ref is not None else float("nan"))
        good = rate >= 0.99 and (ref is None or rate >= rref)
        all_rate_ok &= good
        ref_txt = f"ref {rref:6.1%}" if ref is not None else "ref n/a"
        print(f"{ok(good)}{f'detection rate at {h:.0f} m ({n} frames)':44}{f'{rate:6.1%}  {ref_txt}':>22}  "
              f"{'>= 99 % and >= reference':<28}")
    print(f"{ok(fp_cv == 0)}{'false positives (cv2.aruco)':44}{fp_cv:>22}  {'0':<28}")
    if ref is not None:
        print(f"{'':4}{'false positives (reference)':44}{fp_ref:>22}")
    med_noisy = float(np.median(err_noisy)) if err_noisy else float("nan")
    med_exact = float(np.median(err_exact)) if err_exact else float("nan")
    print(f"{ok(med_noisy <= 0.15)}{'median world error, flight-like pose noise':44}{f'{med_noisy:.3f} m':>22}  "
          f"{'<= 0.15 m':<28}")
    p90 = float(np.percentile(err_noisy, 90)) if err_noisy else float("nan")
    print(f"{'':4}{'  90th percentile':44}{f'{p90:.3f} m':>22}")
    print(f"{'':4}{'  median predicted sigma (largest axis)':44}{f'{float(np.median(sig)):.3f} m':>22}")
    print(f"{'':4}{'median world error, exact pose':44}{f'{med_exact * 100:.2f} cm':>22}")
    cv_med, cv_p95 = float(np.median(cv_ms)), float(np.percentile(cv_ms, 95))
    print(f"{'':4}{'detector ms/frame (cv2.aruco) median / p95':44}{f'{cv_med:.2f} / {cv_p95:.2f}':>22}")
    if ref is not None:
        ref_med, ref_p95 = float(np.median(ref_ms)), float(np.percentile(ref_ms, 95))
        ratio = cv_med / ref_med
        print(f"{'':4}{'detector ms/frame (reference) median / p95':44}{f'{ref_med:.2f} / {ref_p95:.2f}':>22}")
        print(f"{ok(ratio <= 1.5)}{'latency ratio cv / reference (median)':44}{f'{ratio:.2f}':>22}  {'<= 1.5':<28}")
    else:
        print(f"{'':4}{'reference (pupil-apriltags)':44}{'not installed':>22}")
    fps = 1e3 / float(np.mean(render_ms))
    print(f"{ok(fps >= 100)}{'renderer frames/s (mean)':44}{f'{fps:.0f}':>22}  {'>= 100':<28}")
    print(f"{'':4}{'frames rendered':44}{len(render_ms):>22}")
    goals = all_rate_ok and fp_cv == 0 and med_noisy <= 0.15 and fps >= 100
    if ref is not None:
        goals = goals and cv_med / float(np.median(ref_ms)) <= 1.5
    print("all goals met" if goals else "some goals missed")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
