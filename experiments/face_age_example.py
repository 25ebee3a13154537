"""A small age model with the ScatteringFeatures layer inside, trained on flash images + normals.

    python experiments/face_age_example.py [--subjects 32] [--epochs 30] [--threads 1] [--out out/face_age_example]

The synthetic cohort (slope rising 0.05 per decade) is rendered once. Per subject the
model takes the cross-polarized flash frame, the normal map and the region masks; a
learnable 1×1 color mixing of the flash frame feeds the layer, which bins the pixels
softly by angle (``from_images``), fits the absorptive Exponential model to every
region × channel curve and hands slope and β to a linear classifier: young (< 40) or
old (≥ 40). The gradient of the classification loss reaches the color mixing through
the layer's implicit-function backward. Subjects are split 70/30, age-stratified.
"""
from __future__ import annotations

import time
from pathlib import Path

import torch
from sklearn.metrics import balanced_accuracy_score
from torch import nn

from bench_options import experiment_parser
from torchskin.faces import CohortOptions, REGION_LABELS, REGION_NAMES, load_dataset, subject_normals, synthetic_cohort
from torchskin.layers import ScatteringFeatures
from torchskin.training import stratified_split


class FaceAgeModel(nn.Module):
    """flash ``(B, 3, H, W)``, normals ``(B, 3, H, W)``, region masks ``(B, R, H, W)`` → logits ``(B, 2)``."""

    def __init__(self, regions: int, channels: int = 3):
        super().__init__()
        self.color = nn.Conv2d(channels, channels, 1, bias=False)
        with torch.no_grad():
            self.color.weight.copy_(torch.eye(channels).view(channels, channels, 1, 1))
        self.features = ScatteringFeatures(parameters=("slope", "beta"), fixed={"n": 1.37},
                                           bounds={"slope": (0.01, 2.0), "beta": (0.01, 1.0)})
        self.norm = nn.BatchNorm1d(regions * channels * 2, affine=False)
        self.head = nn.Linear(regions * channels * 2, 2)

    def forward(self, flash, normals, masks):
        p = self.features.from_images(self.color(flash).clamp_min(0.0), normals, masks)
        return self.head(self.norm(p.flatten(1).float()))


def load_faces(folder: Path):
    ds = load_dataset(folder)
    flash, normals, masks = [], [], []
    for frames in ds:
        n, valid = subject_normals(frames)
        flash.append(frames.images["flash_cross"])
        normals.append(n * valid)
        labels = frames.regions
        masks.append(torch.stack([labels == REGION_LABELS[r] for r in REGION_NAMES]).float())
    return torch.stack(flash), torch.stack(normals), torch.stack(masks), ds.ages


def main(argv=None) -> int:
    parser = experiment_parser(__doc__, subjects=(32, "cohort size"), epochs=(30, "full-batch training steps"),
                               out=("out/face_age_example", "cohort folder"))
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    t0 = time.perf_counter()
    folder = Path(args.out) / "cohort"
    if not (folder / "subjects.csv").is_file():
        synthetic_cohort(folder, CohortOptions(subjects=args.subjects, age_effect=0.05, size=64), progress=False)
    flash, normals, masks, ages = load_faces(folder)
    y = (ages >= 40).long()
    train, _, test = stratified_split(ages, (0.7, 0.0, 0.3), seed=0)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads; {len(ages)} subjects "
          f"({len(train)} train, {len(test)} test), images {tuple(flash.shape[-2:])}, "
          f"cohort ready in {time.perf_counter() - t0:.1f} s")
    model = FaceAgeModel(masks.shape[1])
    opt = torch.optim.Adam([{"params": model.head.parameters(), "lr": 0.05, "weight_decay": 0.5},
                            {"params": model.color.parameters(), "lr": 0.01}])
    t = time.perf_counter()
    for epoch in range(args.epochs):
        model.train()
        opt.zero_grad()
        loss = nn.functional.cross_entropy(model(flash[train], normals[train], masks[train]), y[train])
        loss.backward()
        opt.step()
        if epoch % 10 == 0 or epoch == args.epochs - 1:
            grad = float(model.color.weight.grad.abs().max())
            print(f"epoch {epoch:3d}  loss {loss.item():.4f}  |∂loss/∂color| {grad:.2e}")
    model.eval()
    with torch.no_grad():
        pred = {s: model(flash[i], normals[i], masks[i]).argmax(-1) for s, i in (("train", train), ("test", test))}
    print(f"trained in {time.perf_counter() - t:.1f} s; balanced accuracy train "
          f"{balanced_accuracy_score(y[train], pred['train']):.3f}, test "
          f"{balanced_accuracy_score(y[test], pred['test']):.3f} (chance 0.5); total {time.perf_counter() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
