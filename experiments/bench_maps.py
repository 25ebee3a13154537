"""Parameter maps: recovery on synthetic captures of real shapes, the Yale B02 face, time, Ray.

    python experiments/bench_maps.py [--threads 1] [--data DIR] [--stride 2] [--figure maps_yaleB02.png]

1. Synthetic captures: the DiLiGenT normal maps (bear, buddha, cat; every ``stride``-th pixel), a
   smooth planted slope map (0.2–0.6, β 0.7, a 0.3, n 1.37), the absorptive-exponential model, the 40
   LEDs of the thesis's dome, Gaussian noise of 1 % of each value. Per object and noise model: Pearson
   r of the fitted slope map against the planted one, median |error|, median stderr and their ratio,
   and r with the pooling prior.
2. Yale B02 (64 real lights, normals from photometric stereo): the share of the face mask (the lit
   face as ``bench_relit_yale.py`` defines it) whose maps are finite; CPU time of the process and
   wall time at ``--threads``; the figure.
3. The same fit with ``--backend ray`` and 2 workers (wall time; the workers' CPU time is not this
   process's). On a machine shared with other work, wall times are noisy: the CPU time is the measure.
4. Memory (``--part memory``, a process of its own): a 1024 × 1024 capture of 40 float32 gray frames
   (a Lambertian sphere, normals from photometric stereo over the whole image), three chunks of
   pixels fitted; the peak resident memory of the process.
"""
from __future__ import annotations

import dataclasses
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from bench_options import experiment_parser
from torchskin.capture.light_capture import LightCapture, load_light_capture
from torchskin.capture.stage import LightStage
from torchskin.config import data_dir
from torchskin.data.photometric import load_diligent_normals, sphere_normals
from torchskin.figures.maps import maps_figure
from torchskin.maps import CurveOptions, MapOptions, fit_maps
from torchskin.maps.synthetic import render_light_capture, smooth_map

MODEL = "absorptive-exponential"
OBJECTS = ("bear", "buddha", "cat")


def planted_maps(mask: torch.Tensor) -> dict[str, torch.Tensor]:
    H, W = mask.shape
    full = {k: torch.full((H, W), v, dtype=torch.float64) for k, v in (("beta", 0.7), ("absorption", 0.3), ("n", 1.37))}
    return {"slope": smooth_map(mask, 0.2, 0.6), **full}


def recovery(maps, planted) -> tuple[float, float, float]:
    ok = maps.status == 0
    truth, got = planted["slope"].numpy()[ok], maps.params["slope"][ok]
    return float(np.corrcoef(truth, got)[0, 1]), float(np.median(np.abs(got - truth))), \
        float(np.median(maps.stderr["slope"][ok]))


def synthetic(root: Path, stride: int) -> None:
    print("| object | pixels | noise model | r | median abs error | median stderr | error / stderr | r with prior |")
    print("|---|---|---|---|---|---|---|---|")
    lights = LightStage.dome(count=40).led_directions
    for name in OBJECTS:
        normals, mask = load_diligent_normals(root / name, torch.float64)
        normals, mask = normals[:, ::stride, ::stride], mask[0, ::stride, ::stride]
        planted = planted_maps(mask)
        cap = render_light_capture(normals, mask, lights, MODEL, planted, noise=0.01, seed=0)
        for noise in ("shot", "uniform"):
            options = MapOptions(curves=CurveOptions(noise=noise))
            plain = fit_maps(cap, MODEL, options)
            pooled = fit_maps(cap, MODEL, dataclasses.replace(options, prior="pool"))
            r, err, se = recovery(plain, planted)
            print(f"| {name} | {int(mask.sum())} | {noise} | {r:.3f} | {err:.4f} | {se:.4f} | {err / se:.2f} | "
                  f"{recovery(pooled, planted)[0]:.3f} |")


def face_mask(cap) -> torch.Tensor:
    """The lit face of Yale B02, as ``bench_relit_yale.py`` takes it: the frontal frame, blurred, above 0.15,
    12 px from the border."""
    base = cap.frames[cap.names.index("yaleB02_P00A+000E+00")][None]
    face = F.avg_pool2d(base, 9, 1, 4)[0, 0] > 0.15
    face[:12], face[-12:], face[:, :12], face[:, -12:] = False, False, False, False
    return face


def timed(cap, **kwargs):
    cpu, wall = time.process_time(), time.perf_counter()
    maps = fit_maps(cap, MODEL, **kwargs)
    return maps, time.process_time() - cpu, time.perf_counter() - wall


def yale(root: Path, figure: str | None, threads: int) -> None:
    cap = load_light_capture(root)
    cap = dataclasses.replace(cap, mask=face_mask(cap))
    maps, cpu, wall = timed(cap)
    face = maps.mask
    finite = np.isfinite(maps.params["slope"]) & np.isfinite(maps.stderr["slope"])
    st = maps.status_counts()
    print(f"Yale B02: {int(face.sum())} face pixels, {st['ok']} fitted, {st['no_data']} no_data; maps finite on "
          f"{100 * finite[face].mean():.1f} % of the face; {cpu:.1f} s CPU, {wall:.1f} s wall at {threads} thread(s); "
          f"samples {maps.counts}")
    if figure:
        maps_figure(figure, maps, title=f"{MODEL} on Yale B02 (64 lights)")
        print(f"figure: {figure}")
    try:
        import ray
    except ImportError:
        print("Ray: not installed")
        return
    remote, _, ray_wall = timed(cap, backend="ray", workers=2)
    same = all(np.array_equal(v, remote.arrays()[k], equal_nan=True) for k, v in maps.arrays().items())
    print(f"Ray, 2 workers, a local instance started and shut down by the fit: {ray_wall:.1f} s wall; maps equal "
          f"to local bit for bit: {same}")
    start = time.perf_counter()
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    started = time.perf_counter() - start
    try:
        timed(cap, backend="ray")                                   # the workers start and import torchskin
        _, _, warm = timed(cap, backend="ray")
    finally:
        ray.shutdown()
    print(f"Ray, 2 workers already running (started in {started:.1f} s): {warm:.1f} s wall, "
          f"{warm / cpu:.2f} × the local fit's CPU time, {warm / wall:.2f} × its wall time")


def memory() -> None:
    size, lights = 1024, LightStage.dome(count=40).led_directions.float()
    normals, inside = sphere_normals(size, torch.float32)
    frames = (0.5 * torch.einsum("nc,chw->nhw", lights, normals).clamp_min(0) * inside).unsqueeze(1)
    mask = torch.zeros(size, size, dtype=torch.bool)
    mask[448:512, 320:512] = True                                     # 12288 pixels: three chunks
    cap = LightCapture(frames, lights, mask, None, tuple(map(str, range(40))), None)
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2 ** 20
    maps = fit_maps(cap, MODEL)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2 ** 20
    print(f"memory: 1024 × 1024 × 40 frames, {maps.status_counts()['ok']} pixels fitted in chunks of 4096: "
          f"peak {peak:.2f} GiB resident ({before:.2f} GiB with the frames alone)")


def main() -> None:
    args = experiment_parser(__doc__, data=(None, "data root (default $TORCHSKIN_DATA)"),
                             stride=(2, "every stride-th pixel of the DiLiGenT maps"),
                             figure=("maps_yaleB02.png", "the Yale B02 figure ('' for none)"),
                             part=("all", "synthetic, yale, memory or all")).parse_args()
    torch.set_num_threads(args.threads)
    if args.part in ("synthetic", "all"):
        synthetic(data_dir(args.data, "diligent_normals"), args.stride)
    if args.part in ("yale", "all"):
        yale(data_dir(args.data, "yaleB02"), args.figure or None, args.threads)
    if args.part == "memory":
        memory()
    elif args.part == "all":
        subprocess.run([sys.executable, __file__, "--part", "memory", "--threads", str(args.threads)], check=True)


if __name__ == "__main__":
    main()
