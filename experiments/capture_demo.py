"""Capture on real data: photometric stereo, the synthetic light stage on real shapes, polarization.

    python experiments/capture_demo.py [--data ../shared/data] [--out out/capture]

Prints the numbers and writes the figures:
  psm/gray           photometric-stereo normals vs the sphere's true normals
  yaleB02            normals and albedo of a real face from its 64 lights
  diligent_normals   gradient images rendered by the rig from each object's true
                     normals, normals recovered: ideal full sphere vs the 40-LED dome
  polarization       the DOP image of a raw IMX250MZR frame
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

import torch

from torchskin.capture import (LightStage, angular_error, photometric_stereo, render_capture, save_normal_map,
                               spherical_gradient_normals)
from torchskin.capture import polarization as pol
from torchskin.data.images import read_image, write_png
from torchskin.data.photometric import load_diligent_normals, load_psm, load_yale, sphere_from_mask
from torchskin.io import save_figure
from torchskin.models import build_model

ROOT = Path(__file__).resolve().parents[1]


def _stats(err: torch.Tensor) -> str:
    return f"mean {float(err.mean()):.2f}°, median {float(err.median()):.2f}°, 95th pct {float(err.quantile(0.95)):.2f}°"


def psm(data: Path, out: Path):
    ps = load_psm(data / "psm", "gray", torch.float64)
    truth, *_ = sphere_from_mask(ps.mask)
    n, albedo, valid = photometric_stereo(ps.images[None], ps.lights, mask=ps.mask[None])
    err = angular_error(n, truth[None], valid)
    print(f"psm/gray: {int(valid.sum())} pixels, angular error {_stats(err)}")
    save_normal_map(out / "psm_gray_normals.png", n[0], valid[0])


def yale(data: Path, out: Path):
    ys = load_yale(data / "yaleB02", torch.float64)
    n, albedo, valid = photometric_stereo(ys.images[None], ys.lights, shadow=0.05, highlight=0.99)
    print(f"yaleB02: {ys.images.shape[0]} lights, {int(valid.sum())} of {valid.numel()} pixels solved, "
          f"mean n_z {float(n[0, 2][valid[0, 0]].mean()):.3f}")
    save_normal_map(out / "yale_normals.png", n[0], valid[0])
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
                cap = render_capture(stage, normals, albedo, mask, model=model)
                im = cap.images
                n, _, valid = spherical_gradient_normals(im["X"], im["Y"], im["Z"], im["Xc"], im["Yc"], im["Zc"],
                                                         mask=mask)
                err = angular_error(n, normals, valid)
                line.append(f"{shading}/{name}: mean {float(err.mean()):.2f}°, 95th {float(err.quantile(0.95)):.2f}°")
                if shading == "skin model" and name == "40-LED dome":
                    save_normal_map(out / f"diligent_{obj}_dome_normals.png", n[0], valid[0])
        print(f"diligent {obj} ({int(mask.sum())} px): " + "; ".join(line))


def polarization(data: Path, out: Path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    raw = read_image(data / "polarization" / "fruits_IMX250MZR.png", torch.float64)
    quad = pol.demosaic(raw[None])
    s = pol.stokes(*quad.unbind(1))
    dop = s.dop[0]
    ok = s.s0[0] > 0.02
    print(f"polarization: {tuple(raw.shape[-2:])} raw → {tuple(dop.shape)} DOP, median {float(dop[ok].median()):.3f}, "
          f"99th pct {float(dop[ok].quantile(0.99)):.3f}")
    fig, axes = plt.subplots(1, 2, figsize=(12, 5))
    axes[0].imshow(s.s0[0] / s.s0[0].quantile(0.99), cmap="gray", vmin=0, vmax=1)
    axes[0].set_title("S0 (intensity)")
    im = axes[1].imshow(dop * ok, cmap="magma", vmin=0, vmax=0.5)
    axes[1].set_title("degree of linear polarization")
    fig.colorbar(im, ax=axes[1], fraction=0.04)
    for ax in axes:
        ax.axis("off")
    fig.tight_layout()
    save_figure(fig, out / "fruits_dop.png", dpi=90)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", default=str(ROOT.parent / "shared" / "data"))
    parser.add_argument("--out", default="out/capture")
    parser.add_argument("--stride", type=int, default=2, help="DiLiGenT subsampling (1 = full 612×512)")
    args = parser.parse_args(argv)
    data, out = Path(args.data), Path(args.out)
    t = time.perf_counter()
    psm(data, out)
    yale(data, out)
    diligent(data, out, args.stride)
    polarization(data, out)
    print(f"done in {time.perf_counter() - t:.1f} s; figures in {out}")


if __name__ == "__main__":
    main()
