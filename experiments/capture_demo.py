"""Capture on real data: photometric stereo, the synthetic light stage on real shapes, polarization.

    python experiments/capture_demo.py [--data DIR] [--out out/capture] [--stride 2] [--threads 1] [--quiet]

--data is the folder holding the data sets (default $TORCHSKIN_DATA, else ../shared/data
beside the repository); a missing data set is skipped with a note. Prints the numbers and
writes the figures (normal maps as 16-bit PNGs for programs, with a ``*_view.png`` beside
each for people):
  psm/gray           photometric-stereo normals vs the sphere's true normals
  yaleB02            normals and albedo of a real face from its 64 lights
  diligent_normals   gradient images rendered by the rig from each object's true
                     normals, normals recovered: ideal full sphere vs the 40-LED dome
  polarization       the DOP image of a raw IMX250MZR frame
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import torch
from tqdm.auto import tqdm

from torchskin.capture import (LightStage, Materials, angular_error, photometric_stereo, render_capture,
                               spherical_gradient_normals)
from torchskin.capture import polarization as pol
from torchskin.config import DATA_VARIABLE
from torchskin.data.images import read_image, write_png
from torchskin.data.normal_maps import save_normal_map
from torchskin.data.photometric import load_diligent_normals, load_psm, load_yale, sphere_from_mask
from torchskin.errors import InputError
from torchskin.figures import normal_map_figure
from torchskin.io import prepare_output_dir, save_figure
from torchskin.models import build_model

ROOT = Path(__file__).resolve().parents[1]


def _stats(err: torch.Tensor) -> str:
    return f"mean {float(err.mean()):.2f}°, median {float(err.median()):.2f}°, 95th pct {float(err.quantile(0.95)):.2f}°"


def _normal_maps(path: Path, normals: torch.Tensor, valid: torch.Tensor, title: str):
    save_normal_map(path, normals, valid)
    normal_map_figure(path.with_name(path.stem + "_view.png"), normals, valid, title=title)


def psm(data: Path, out: Path):
    ps = load_psm(data / "psm", "gray", torch.float64)
    truth, *_ = sphere_from_mask(ps.mask)
    n, albedo, valid = photometric_stereo(ps.images[None], ps.lights, mask=ps.mask[None])
    err = angular_error(n, truth[None], valid)
    print(f"psm/gray: {int(valid.sum())} pixels, angular error {_stats(err)}")
    _normal_maps(out / "psm_gray_normals.png", n[0], valid[0], "psm gray sphere: photometric-stereo normals")


def yale(data: Path, out: Path):
    ys = load_yale(data / "yaleB02", torch.float64)
    n, albedo, valid = photometric_stereo(ys.images[None], ys.lights, shadow=0.05, highlight=0.99)
    print(f"yaleB02: {ys.images.shape[0]} lights, {int(valid.sum())} of {valid.numel()} pixels solved, "
          f"mean n_z {float(n[0, 2][valid[0, 0]].mean()):.3f}")
    _normal_maps(out / "yale_normals.png", n[0], valid[0], "Yale B02: photometric-stereo normals (64 lights)")
    write_png(out / "yale_albedo.png", (albedo[0] / albedo[0].quantile(0.99)).clamp(0, 1))


def diligent(data: Path, out: Path, stride: int):
    skin = build_model("absorptive-exponential", slope=0.35, beta=0.8, n=1.38, absorption=0.3, dtype=torch.float64)
    stages = {"ideal sphere": LightStage.ideal(), "40-LED dome": LightStage.dome()}
    for obj in ("bear", "buddha", "cat"):
        normals, mask = load_diligent_normals(data / "diligent_normals" / obj, torch.float64)
        normals, mask = normals[None, :, ::stride, ::stride], mask[None, :, ::stride, ::stride]
        albedo = 0.6 * mask.to(torch.float64)
        line = []
        for shading, model in (("Lambert", None), ("skin model", skin)):
            for name, stage in stages.items():
                if model is not None and name == "ideal sphere":
                    stage = LightStage.ideal(samples=600)
                cap = render_capture(stage, normals, albedo, mask, materials=Materials(model=model))
                im = cap.images
                n, _, valid = spherical_gradient_normals(im["X"], im["Y"], im["Z"], im["Xc"], im["Yc"], im["Zc"],
                                                         mask=mask)
                err = angular_error(n, normals, valid)
                line.append(f"{shading}/{name}: mean {float(err.mean()):.2f}°, 95th {float(err.quantile(0.95)):.2f}°")
                if shading == "skin model" and name == "40-LED dome":
                    _normal_maps(out / f"diligent_{obj}_dome_normals.png", n[0], valid[0],
                                 f"DiLiGenT {obj}: normals from the 40-LED dome, skin model")
        print(f"diligent {obj} ({int(mask.sum())} px): " + "; ".join(line))


def polarization(data: Path, out: Path):
    import matplotlib.pyplot as plt

    raw = read_image(data / "polarization" / "fruits_IMX250MZR.png", torch.float64, encoding="linear")
    quad = pol.demosaic(raw[None])
    s = pol.stokes(*quad.unbind(1))
    dop = s.dop[0]
    ok = s.s0[0] > 0.02
    print(f"polarization: {tuple(raw.shape[-2:])} raw → {tuple(dop.shape)} DOP, median {float(dop[ok].median()):.3f}, "
          f"99th pct {float(dop[ok].quantile(0.99)):.3f}")
    fig, axes = plt.subplots(1, 2, figsize=(12, 5), layout="constrained")
    axes[0].imshow((s.s0[0] / s.s0[0].quantile(0.99)).numpy(), cmap="gray", vmin=0, vmax=1)
    axes[0].set_title("S0 (intensity)")
    im = axes[1].imshow((dop * ok).numpy(), cmap="magma", vmin=0, vmax=0.5)
    axes[1].set_title("degree of linear polarization")
    fig.colorbar(im, ax=axes[1], fraction=0.04, label="DOP ρ = √(S1² + S2²)/S0 (0 where S0 ≤ 0.02)")
    for ax in axes:
        ax.axis("off")
    fig.suptitle("IMX250MZR frame (fruits), super-pixel demosaicing")
    save_figure(fig, out / "fruits_dop.png", dpi=90)


STEPS = {"psm": psm, "yaleB02": yale, "diligent_normals": diligent, "polarization": polarization}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", help=f"folder holding the data sets (default ${DATA_VARIABLE}, else "
                                       "../shared/data beside the repository)")
    parser.add_argument("--out", default="out/capture", help="output folder (default out/capture)")
    parser.add_argument("--stride", type=int, default=2, help="DiLiGenT subsampling, 1 = full 612×512 (default 2)")
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads (default 1)")
    parser.add_argument("--quiet", action="store_true", help="no progress bar (default: shown on a terminal)")
    args = parser.parse_args(argv)
    os.environ.setdefault("MPLBACKEND", "Agg")
    torch.set_num_threads(args.threads)
    source = "--data" if args.data else f"${DATA_VARIABLE}" if os.environ.get(DATA_VARIABLE) else "the default"
    data = Path(args.data or os.environ.get(DATA_VARIABLE) or ROOT.parent / "shared" / "data")
    try:
        out = prepare_output_dir(args.out)
        present = {name: step for name, step in STEPS.items() if (data / name).is_dir()}
        for name in (n for n in STEPS if n not in present):
            print(f"note: skipping {name}: no folder {data / name} (data from {source}; "
                  f"pass --data or set {DATA_VARIABLE})")
        if not present:
            print(f"capture_demo: error: no data set found in {data}", file=sys.stderr)
            return 2
        t = time.perf_counter()
        for name, step in tqdm(present.items(), desc="capture demo", disable=args.quiet or not sys.stderr.isatty()):
            step(data, out, args.stride) if step is diligent else step(data, out)
    except KeyboardInterrupt:
        print("capture_demo: interrupted; files already written are complete", file=sys.stderr)
        return 130
    except (OSError, InputError) as exc:
        print(f"capture_demo: error: {exc}", file=sys.stderr)
        return 2
    print(f"done in {time.perf_counter() - t:.1f} s; figures in {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
