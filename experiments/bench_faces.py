"""Time and quality of the face study's data side: faces found on real portraits, and regions
on the default synthetic cohort, per face detector.

    python experiments/bench_faces.py [--subjects 48] [--size 112] [--threads 1] [--portraits DIR]

Portraits: every JPEG in ``fairface_sample`` (``$TORCHSKIN_DATA``, else ``../shared/data``),
decoded from sRGB to linear, goes through ``detect_face_box`` with each installed detector; a
face counts as found when the box is the portrait's own (its center within 20 % of the width and
25 % of the height from the image's center, its width 15–90 % of the image's). Prints the found
rate and the CPU time per image.

Cohort: renders the Table 5.1 cohort (``synthetic_cohort``; 40-LED dome, rigid motion of the
gradient frames), loads it, and times ``extract_curves`` twice in the same process: with the
stored regions (``regions.png``, the ground truth) and with automatic regions (the default
detector + normal-map landmarks, the files hidden), whose ratio is the cost of finding the
regions. Then, per detector, the IoU of the automatic regions with the truth per region (worst
and median over subjects) and the CPU time per subject. Prints the thread count.
"""
from __future__ import annotations

import argparse
import os
import shutil
import statistics
import tempfile
import time
from pathlib import Path

import torch

from torchskin.faces import (REGION_NAMES, CohortOptions, FaceNotFoundError, automatic_regions, detect_face_box,
                             extract_curves, landmark_detector_available, load_dataset, region_iou, resolve_detector, synthetic_cohort)


def detectors() -> list[str]:
    return ["haar", "yunet"] if landmark_detector_available() else ["haar"]


def read_linear(path: Path) -> torch.Tensor:
    """An 8-bit sRGB JPEG → linear RGB ``(3, H, W)`` float64 (IEC 61966-2-1)."""
    import cv2

    v = torch.from_numpy(cv2.imread(str(path), cv2.IMREAD_COLOR)[..., ::-1].copy()).permute(2, 0, 1).double() / 255
    return torch.where(v <= 0.04045, v / 12.92, ((v + 0.055) / 1.055) ** 2.4)


def is_portrait_face(box, H: int, W: int) -> bool:
    x, y, w, h = box
    return abs(x + w / 2 - W / 2) < 0.2 * W and abs(y + h / 2 - H / 2) < 0.25 * H and 0.15 * W < w < 0.9 * W


def portraits(folder: Path) -> None:
    files = sorted(folder.glob("*.jpg"))
    if not files:
        print(f"portraits: no JPEG in {folder}; leg skipped")
        return
    images = [read_linear(f) for f in files]
    print(f"portraits: {len(files)} in {folder.name}/")
    for det in detectors():
        found, missed = 0, []
        t0 = time.process_time()
        for f, img in zip(files, images):
            try:
                ok = is_portrait_face(detect_face_box(img, detector=det), *img.shape[-2:])
            except FaceNotFoundError:
                ok = False
            found += ok
            if not ok:
                missed.append(f.stem)
        t = (time.process_time() - t0) / len(files)
        print(f"  {det:6s} found {found}/{len(files)} = {100 * found / len(files):.1f} %  "
              f"CPU {t * 1e3:.0f} ms/image  missed: {', '.join(missed) or 'none'}")


def cohort(args) -> None:
    tmp = Path(tempfile.mkdtemp())
    try:
        t0 = time.perf_counter()
        root = synthetic_cohort(tmp / "cohort", CohortOptions(subjects=args.subjects, size=args.size), progress=False)
        t_render = time.perf_counter() - t0
        t0 = time.perf_counter()
        ds = load_dataset(root)
        t_load = time.perf_counter() - t0
        t0 = time.perf_counter()
        fc = extract_curves(ds, progress=False)
        t_given = time.perf_counter() - t0
        truth = {s: ds.load(s).regions for s in ds.subjects}
        for p in root.glob("*/regions.png"):
            p.unlink()
        ds = load_dataset(root)
        t0 = time.perf_counter()
        fc_auto = extract_curves(ds, progress=False)
        t_auto = time.perf_counter() - t0
        print(f"cohort: render + write: {t_render:.1f} s ({t_render / args.subjects * 1e3:.0f} ms/subject)")
        print(f"load (validates every file): {t_load:.2f} s")
        print(f"curves, stored regions: {t_given:.2f} s; automatic regions ({resolve_detector()}): {t_auto:.2f} s "
              f"(ratio {t_auto / t_given:.2f}); skipped: {len(fc_auto.skipped)}")
        frames = [ds.load(s) for s in ds.subjects]
        for det in detectors():
            ious = {name: [] for name in REGION_NAMES}
            t0 = time.process_time()
            for f in frames:
                r = automatic_regions(f.images["flash_cross"], f.normals, f.mask, subject=f.subject, detector=det)
                for name, v in region_iou(r.labels, truth[f.subject]).items():
                    ious[name].append(v)
            t = (time.process_time() - t0) / len(frames)
            print(f"  {det:6s} CPU {t * 1e3:.0f} ms/subject (automatic_regions)")
            for name, v in ious.items():
                print(f"    IoU {name:12s} worst {min(v):.3f}  median {statistics.median(v):.3f}")
        print(f"curves: {tuple(fc.measurements.radiance.shape)} (subjects, regions, channels, bins); "
              f"median pixels per region {float(fc.counts.sum(-1).median()):.0f}")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def main() -> None:
    import cv2

    data = Path(os.environ.get("TORCHSKIN_DATA", Path(__file__).resolve().parents[1] / ".." / "shared" / "data"))
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--subjects", type=int, default=48, help="cohort size (default 48, Table 5.1)")
    ap.add_argument("--size", type=int, default=112, help="image height in pixels (default 112)")
    ap.add_argument("--threads", type=int, default=1,
                    help="torch threads (default 1, as the CLI: see the README, Threads)")
    ap.add_argument("--portraits", type=Path, default=data / "fairface_sample", help="folder of sRGB JPEG portraits")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    cv2.setNumThreads(args.threads)
    print(f"threads: {torch.get_num_threads()} (torch), {cv2.getNumThreads()} (OpenCV), "
          f"OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS', 'unset')} (YuNet); detectors: {', '.join(detectors())}")
    portraits(args.portraits)
    print(f"subjects: {args.subjects}, size: {args.size} px")
    cohort(args)


if __name__ == "__main__":
    from results_docs import run_with_docs  # --write-docs: this run's tables onto docs/results.md

    raise SystemExit(run_with_docs(main, "bench_faces"))
