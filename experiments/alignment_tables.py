"""Tables 4.9 and 4.10 of the thesis reproduced on light-stage captures of real shapes, and the
flash-frame alignment the thesis could not do.

Shapes: the Yale B02 face (normals and albedo by photometric stereo from its 64 real images) and
the DiLiGenT bear, buddha and cat (ground-truth normal maps), rendered on the 40-LED dome with
a skin-like albedo (`torchskin.capture.skin_color.pigment_albedo`: from the Yale albedo for the
face, from a smooth random pigment map for the objects) and sensor noise.

- Table 4.9: the complement of each gradient pair rotated clockwise by 0–40° (4° steps) and
  aligned back by `torchskin.align.align_pair`; E_align (eq 4.18, μ and σ) of (X, C − X̂).
- Table 4.10: the complement rotated by 8° and its brightness scaled by 1.05–1.35.
- Flash: color transform (M, b), flash fall-off 0.3 and 3–8 px rigid motion of every frame
  but C; `align_capture` with and without the rendered color checker; EPE against the ground
  truth over the face mask and E_align before/after.

The computation and the thesis's values: `torchskin.studies.thesis.alignment_tables`; this script
finds the shapes in the shared data, runs it and writes the report, the figure and (``--write-docs``)
the results page's region.

Run: ``python experiments/alignment_tables.py [--data DIR] [--out DIR] [--figure PNG] [--quick]``
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

import torch

from torchskin.capture import LightStage
from torchskin.io import write_text
from torchskin.studies.thesis.alignment_tables import (ANGLES, BRIGHTNESS, READ_NOISE, SHOT_NOISE, SUPERSAMPLE,
                                                      face_sample, flash_experiment, flash_markdown, gradient_tables,
                                                      markdown_tables, object_sample)

REPO = Path(__file__).resolve().parents[1]


def samples(data: Path, quick: bool, objects: int = 3):
    out = {}
    yale = data / "yaleB02"
    if (yale / "yaleB02_P00A+000E+00.pgm").exists():
        out["1"] = [("Yale B02 face", *face_sample(yale))]
    else:
        print(f"note: {yale} not found, sample 1 (face) skipped", file=sys.stderr)
    objs = []
    for i, name in enumerate(("bear", "buddha", "cat")[:1 if quick else objects]):
        folder = data / "diligent_normals" / name
        if (folder / "normal_map.png").exists():
            objs.append((f"DiLiGenT {name}", *object_sample(folder, stride=2 if quick else 1, seed=i)))
        else:
            print(f"note: {folder} not found, skipped", file=sys.stderr)
    if objs:
        out["2"] = objs
    return out


def figure_4_14(run, path: Path) -> Path:
    """Before/after difference images of the pair (C, X) and of the flash, like the thesis's Fig 4.14."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from torchskin.io import save_figure

    res, moved = run["result"], run["moved"]
    mask = res.mask[0, 0]
    C, X, Xc = moved.images["C"], moved.images["X"], moved.images["Xc"]
    g = res.gains["X"][0]
    before = ((C - g * Xc) - X).abs().mean(1)[0] * mask
    after = ((C - g * res.images["Xc"]) - res.images["X"]).abs().mean(1)[0] * mask
    fb = res.before["flash_cross"].ep[0, 0] * mask
    fa = res.after["flash_cross"].ep[0, 0] * mask
    fig, axes = plt.subplots(1, 4, figsize=(13, 4), constrained_layout=True)
    vmax = float(before.quantile(0.99))
    for ax, img, title, vm in ((axes[0], before, "|C − X̂ − X| before", vmax),
                               (axes[1], after, "|C − X̂ − X| after", vmax),
                               (axes[2], fb, "flash E_P (%) before", 60.0),
                               (axes[3], fa, "flash E_P (%) after", 60.0)):
        im = ax.imshow(img.numpy(), cmap="magma", vmin=0, vmax=vm)
        ax.set_title(title)
        ax.axis("off")
        fig.colorbar(im, ax=ax, shrink=0.7, label="|difference|" if "|" in title[:2] else "E_P (%)")
    fig.suptitle(f"{run['name']}: alignment error before / after (cf. thesis Fig 4.14)")
    return save_figure(fig, path, dpi=110)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--data", default=os.environ.get("TORCHSKIN_DATA", str(Path(__file__).resolve().parents[1]
                                                                                / ".." / "shared" / "data")),
                        help="the shared data folder (default $TORCHSKIN_DATA or ../shared/data)")
    parser.add_argument("--out", default="experiments/out/alignment", help="output folder (default %(default)s)")
    parser.add_argument("--figure", default=None,
                        help="the Fig 4.14-like figure (default: the results page's, docs/alignment_fig_4_14.png; "
                             "with --quick OUT/alignment_fig_4_14.png)")
    parser.add_argument("--quick", action="store_true", help="one DiLiGenT shape at half resolution, fewer columns")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (default %(default)s)")
    parser.add_argument("--objects", type=int, default=3, choices=(1, 2, 3),
                        help="DiLiGenT shapes in sample 2: bear[, buddha[, cat]] (default %(default)s)")
    parser.add_argument("--skip-tables", action="store_true", help="only the flash experiment")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    print(f"threads: {torch.get_num_threads()}")
    shapes = samples(Path(args.data), args.quick, args.objects)
    if not shapes:
        print(f"error: no data under {args.data} (set TORCHSKIN_DATA)", file=sys.stderr)
        return 2
    out = Path(args.out)
    report = ["# Alignment: Tables 4.9/4.10 and the flash frame", "",
              f"Rig: 40-LED dome, sensor noise read {READ_NOISE}, shot {SHOT_NOISE}; torch threads "
              f"{torch.get_num_threads()}. E_align (eq 4.18, threshold 15 %) over the subject's mask, as the thesis; "
              "beside it over the inner mask (the mask less its outermost 2 pixels, where a resampled frame mixes "
              "in the black background, which no flow can undo). DiLiGenT shapes at their native resolution; "
              f"each camera pixel integrates {SUPERSAMPLE} × {SUPERSAMPLE} rendered samples.", ""]
    ok_all = True
    if not args.skip_tables:
        angles = ANGLES[::2] if args.quick else ANGLES
        bright = BRIGHTNESS[::3] if args.quick else BRIGHTNESS
        t0 = time.perf_counter()
        results = gradient_tables(shapes, angles, bright)
        text, ok = markdown_tables(results, angles, bright, shapes)
        ok_all &= ok
        verdict = f"Every column ≤ the thesis: **{'yes' if ok else 'no'}**"
        report += ["Sample 1: " + ", ".join(s[0] for s in shapes.get("1", [])) + "; sample 2: " +
                   ", ".join(s[0] for s in shapes.get("2", [])) + f" (mean). {time.perf_counter() - t0:.0f} s.", "",
                   text, verdict, ""]
        print(text)
        print(verdict)
        write_text(out / "alignment_tables.md", "\n".join(report) + "\n")
        report = ["# Alignment: the flash frame", ""]
    runs = []
    face = shapes.get("1", shapes.get("2"))[0]
    for stage_name, stage in (("dome", LightStage.dome()), ("ideal", LightStage.ideal())):
        for exposure in (math.pi, 1.0):
            for checker in (True, False):
                runs.append((stage_name, checker, flash_experiment(face[0], *face[1:], stage, checker=checker, exposure=exposure)))
    text, ok = flash_markdown(runs)
    ok_all &= ok
    text += f"\nFlash criterion met: **{'yes' if ok else 'no'}**\n"
    report += ["### Flash frame (color transform, fall-off 0.3, 3–8 px rigid motion)", "",
               "`align_capture(..., stage=stage)`: the flash rendering's normals and albedo invert the stage's "
               "known LEDs (`stage_gradient_normals`); with a checker, the fall-off is read off the chart. "
               "Flash exposure 1 is the rig's default (a surface facing the flash reads 1/π of C); π exposes "
               "the flash frame like C. The criterion (EPE < 1 px, E_align ≤ 1.5× the gradient pairs') is "
               "checked for flash_cross in every row and for flash_co (compared in the UV plane, which keeps "
               "about a third of the signal) at exposure π.", "", text,
               "", "Per-frame report of the dome run with a checker:", "", runs[0][2]["result"].report(),
               f"align_capture took {runs[0][2]['seconds']:.1f} s ({tuple(face[1].shape[-2:])} pixels)."]
    print(text)
    figure = Path(args.figure) if args.figure else (out if args.quick else REPO / "docs") / "alignment_fig_4_14.png"
    figure_4_14(runs[0][2], figure)
    write_text(out / "alignment_flash.md", "\n".join(report) + "\n")
    shown = figure.resolve().relative_to(REPO) if figure.resolve().is_relative_to(REPO) else figure
    print(f"wrote {out} (alignment_tables.md, alignment_flash.md) and {shown}")
    # a criterion not met is a result to show, not a failed run: the verdicts are in the output
    print(f"Every criterion met: **{'yes' if ok_all else 'no'}**")
    return 0


if __name__ == "__main__":
    from results_docs import run_with_docs  # --write-docs: this run's tables onto docs/results.md

    raise SystemExit(run_with_docs(main, "alignment_tables"))
