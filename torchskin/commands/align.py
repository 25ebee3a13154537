"""``torchskin align``: align a light-stage capture folder onto its constant frame C.

Reads the frames ``X, Y, Z, Xc, Yc, Zc, C, flash_cross[, flash_co]`` (PNG, TIFF or NPY; 8-bit
files as sRGB, 16-bit and float ones as linear RGB; :func:`torchskin.capture.files.load_capture`), runs
:func:`torchskin.align.align_capture`
and writes into ``--out``: the aligned frames (16-bit PNG and ``.npy``), the flows
(``.npy`` in pixels, warp convention, and a color-wheel PNG: hue = direction, brightness =
length, OpenCV's HSV coding) and ``report.md`` (E_align before/after per frame, pattern gains,
failures). The run writes into a fresh folder beside ``--out`` and swaps it in whole when it
finishes (:func:`torchskin.io.staged_output`): a reader sees the previous output or the new one,
never a mix, and an interrupted run leaves the previous one. A previous alignment's output (its
manifest lists ``report.md`` and ``C.npy``) is replaced, keeping any file the manifest does not
list; a folder holding anything else is refused unless ``--overwrite``, and an ``--out`` over the
capture always. A ``checker.yaml`` beside the frames gives the color chart
(:mod:`torchskin.align.checker_file`). Exit 1 when a frame is not aligned or a gradient pair
does not add up to C.
"""
from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from torchskin.errors import InputError

from .output_options import add_output_options

# what every alignment writes: a folder whose manifest lists them is a previous output, replaced without --overwrite
OWNED = ("report.md", "C.npy")


def register(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("align", help="align a light-stage capture (gradients and flash) onto its C frame",
                              description=__doc__.split("\n\n")[0])
    p.add_argument("--capture", required=True, help="folder with the frames X, Y, Z, Xc, Yc, Zc, C, flash_cross "
                                                    "[, flash_co] as .png/.tif/.jpg/.npy or RAW, and an optional "
                                                    "checker.yaml (required)")
    add_output_options(p, "alignment", "output folder (required; created if missing; a previous alignment's output "
                                       "is replaced, a folder of other files refused unless --overwrite; not inside "
                                       "--capture)", required=True)
    p.add_argument("--mask", default=None, help="mask image of the subject in C's frame (default: C above 5 %% "
                                                "of its maximum)")
    p.add_argument("--method", default="variational", choices=("variational", "dis", "deepflow", "tvl1", "farneback"),
                   help="optical flow method (default %(default)s)")
    p.add_argument("--no-flash", action="store_true", help="align only the gradient frames (default: off)")
    p.add_argument("--joint-steps", type=int, default=150,
                   help="steps of the joint flash optimization (default %(default)s)")
    p.add_argument("--flash-direction", type=float, nargs=3, default=None, metavar=("X", "Y", "Z"),
                   help="direction towards the flash, camera frame (default: the stage's for dome/ideal, "
                        "else 0 0 1, along the view)")
    p.add_argument("--stage", default="none",
                   help="the light stage's LEDs, to invert the gradients exactly for the flash rendering: "
                        "'dome' (the thesis's 40-LED dome), 'ideal' (continuous full-sphere gradients), or a "
                        ".npy/.txt file of LED directions (N, 3) in the camera frame (x right, y up, z to the "
                        "camera); 'none': the closed form of Ma et al. (default %(default)s)")
    return p


def _flash_direction(args, stage) -> tuple[float, float, float]:
    if args.flash_direction is not None:
        flash_direction = tuple(args.flash_direction)
        if not all(math.isfinite(v) for v in flash_direction) or not any(flash_direction):
            raise InputError(f"--flash-direction: expected three finite numbers, not all zero, got {flash_direction}")
        return flash_direction
    if args.stage in ("dome", "ideal"):
        return tuple(stage.flash_direction.tolist())
    return (0.0, 0.0, 1.0)


def _write_outputs(folder, res, capture: str) -> list[str]:
    """The aligned frames, flows and report.md into ``folder``; returns the capture's problems."""
    from torchskin.align.flow_colors import flow_color_wheel
    from torchskin.data.images import write_npy, write_png
    from torchskin.io import shown_path, write_text

    top = max(float(res.images["C"].max()), 1e-12)
    for name, img in res.images.items():
        write_png(folder / f"{name}.png", img[0] / top, bits=16)
        write_npy(folder / f"{name}.npy", img[0].permute(1, 2, 0).cpu().numpy())
    longest = max(float(f.norm(dim=1).max()) for f in res.flows.values())
    for name, flow in res.flows.items():
        if name == "C":
            continue
        # display colors, stored as given
        write_png(folder / f"flow_{name}.png", flow_color_wheel(flow[0], longest or None), encoding="linear")
        write_npy(folder / f"flow_{name}.npy", flow[0].permute(1, 2, 0).cpu().numpy())
    failed = [n for n, f in res.failed.items() if bool(f[0])]
    problems = res.problems(0) + [f"{n} not aligned" for n in failed]      # the cause first
    text = (f"# Alignment of {shown_path(capture)}\n\nFlows: `flow_<frame>.npy` (H, W, 2) in pixels with "
            f"`warp(frame, flow) = aligned` (x right, y down); color wheel up to {longest:.2f} px.\n\n"
            + res.report() + ("\n**Not aligned:** " + ", ".join(failed) + "\n" if failed else ""))
    write_text(folder / "report.md", text)
    return problems


def run(args) -> int:
    import torch

    from torchskin.align import FlashOptions, PairOptions, align_capture
    from torchskin.align.checker_file import read_checker_file
    from torchskin.capture.files import load_capture, load_stage
    from torchskin.data.images import read_image
    from torchskin.io import check_apart, shown_path, staged_output

    check_apart(args.out, {"--capture": args.capture, "--mask": args.mask})
    if args.joint_steps < 0:
        raise InputError(f"--joint-steps: expected 0 or more steps, got {args.joint_steps}")
    stage = load_stage(args.stage)
    flash = FlashOptions(mode="skip" if args.no_flash else "render", direction=_flash_direction(args, stage),
                         joint_steps=args.joint_steps)
    # a bad output folder fails before the work
    with staged_output(args.out, owned=OWNED, overwrite=args.overwrite, command="torchskin align") as folder:
        frames = load_capture(args.capture)
        if not args.no_flash and "flash_cross" not in frames:
            raise FileNotFoundError(f"capture: {shown_path(args.capture)} has no flash_cross frame; give --no-flash "
                                    "to align the gradient frames only")
        mask = None
        if args.mask:
            m = read_image(args.mask, torch.float64, encoding="linear")
            mask = (m.mean(0, keepdim=True) > 0.5).unsqueeze(0)
        checker = read_checker_file(args.capture, frames["C"].shape[-2:]) if not args.no_flash else None
        res = align_capture(frames, mask=mask, pairs=PairOptions(method=args.method), flash=flash, stage=stage,
                            progress=args.progress, checker=checker)
        problems = _write_outputs(folder, res, args.capture)
    print(res.report(), end="")
    print(f"wrote {len(res.images)} frames, {len(res.flows) - 1} flows and {shown_path(Path(args.out) / 'report.md')}")
    for problem in problems:
        print(f"problem: {problem}", file=sys.stderr)
    return 1 if problems else 0
