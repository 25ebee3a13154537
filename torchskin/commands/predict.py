"""``torchskin predict``: the age groups of new subjects from a model ``torchskin train`` left.

The checkpoint brings the head, the feature normalization and the fit settings; the new
subjects' physics are fitted to their own curves with those settings (they are not in the
checkpoint), then the trained head, frozen, predicts. ``predictions.csv`` (written
atomically into ``--out``) has one row per subject: ``subject``, ``age_group`` (conventions: Faces and age:
20, 30, 40 or 50), ``p_20`` … ``p_50`` (the group probabilities), ``without_data`` (the regions,
or ``region:channel`` curves, that had no data to fit: the head left their features out) and, where
the head regresses age (``head_options.age_loss: mse``), ``predicted_age``.
"""
from __future__ import annotations

import argparse
import logging
import warnings
from pathlib import Path


def register(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("predict", help="predict the age groups of a dataset's subjects with a trained model",
                              description=__doc__.split("\n\n")[1])
    p.add_argument("--checkpoint", required=True, metavar="CKPT", help="a checkpoint written by 'torchskin train'")
    p.add_argument("--data", required=True, metavar="DATASET",
                   help="a capture dataset folder (the format of torchskin.faces.load_dataset)")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder; predictions.csv is written there")
    p.add_argument("--batch-size", type=int, default=16, metavar="N", help="subjects fitted together")
    return p


def prediction_rows(subjects, outputs: list[dict], layout: dict, *, regresses: bool) -> list[dict]:
    """One row per subject from :meth:`~torchskin.training.JointAgeModule.predict_step` outputs
    (``layout``: the module's, naming the regions and channels of ``missing``).

    Example:
        >>> out = [{"index": torch.tensor([1]), "group": torch.tensor([2]),
        ...         "probabilities": torch.tensor([[0.1, 0.2, 0.6, 0.1]]), "age": torch.tensor([43.5]),
        ...         "missing": torch.tensor([[[False, False], [True, True]]])}]
        >>> prediction_rows(["S1", "S2"], out, {"regions": ["forehead", "nose"], "channels": ["R", "G"]},
        ...                 regresses=False)
        [{'subject': 'S2', 'age_group': 40, 'p_20': 0.1, 'p_30': 0.2, 'p_40': 0.6, 'p_50': 0.1, 'without_data': 'nose'}]
    """
    from ..faces.age_groups import AGE_GROUPS

    rows = []
    for out in outputs:
        for i, g, p, age, missing in zip(out["index"].tolist(), out["group"].tolist(), out["probabilities"].tolist(),
                                         out["age"].tolist(), out["missing"]):
            row = {"subject": subjects[i], "age_group": AGE_GROUPS[g],
                   **{f"p_{k}": round(v, 6) for k, v in zip(AGE_GROUPS, p)},
                   "without_data": _without_data(missing, layout["regions"], layout["channels"])}
            if regresses:
                row["predicted_age"] = round(age, 3)
            rows.append(row)
    return rows


def _without_data(missing, regions, channels) -> str:
    """``missing (R, C)`` → ``"nose"`` for a region with no curve, ``"nose:B"`` for some of its channels."""
    names = []
    for region, row in zip(regions, missing.tolist()):
        if all(row):
            names.append(region)
        else:
            names += [f"{region}:{c}" for c, m in zip(channels, row) if m]
    return " ".join(names)



def run(args) -> int:
    import pytorch_lightning as pl

    from ..errors import InputError
    from ..faces.dataset_files import missing_subjects_csv
    from ..io import check_apart, check_output_dir, csv_text, write_text
    from ..training import FaceCurvesDataModule, JointAgeModule
    from ..training.checkpoint import read_checkpoint
    from ..training.run import interrupts_raised

    if args.batch_size < 1:
        raise InputError(f"--batch-size: expected at least 1 subject, got {args.batch_size}")
    check_apart(args.out, {"--data": args.data})
    read_checkpoint(args.checkpoint, "--checkpoint")
    if not Path(args.data).is_dir():
        raise FileNotFoundError(f"--data: {args.data}: no such dataset folder")
    if not (Path(args.data) / "subjects.csv").exists():
        raise missing_subjects_csv(Path(args.data), "--data")
    # checked now, made when predictions.csv is written: nothing is created before the dataset is read
    out = check_output_dir(args.out)
    module = JointAgeModule.load_from_checkpoint(args.checkpoint, map_location="cpu", weights_only=True)
    dm = FaceCurvesDataModule(dataset=str(args.data), regions=module.layout["regions"],
                              channels=module.layout["channels"], batch_size=args.batch_size)
    # Lightning's INFO notices (accelerators found, tips) are not this command's output
    notices = [logging.getLogger(n) for n in ("pytorch_lightning", "lightning_fabric")]
    levels = [log.level for log in notices]
    try:
        for log in notices:
            log.setLevel(logging.WARNING)
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=".*does not have many workers")
            # Lightning's own notice about its internals, not about this run
            warnings.filterwarnings("ignore", message=r".*isinstance\(treespec, LeafSpec\)` is deprecated")
            trainer = pl.Trainer(accelerator="auto", devices=1, logger=False, enable_checkpointing=False,
                                 enable_model_summary=False, enable_progress_bar=bool(args.progress))
            with interrupts_raised(trainer):
                outputs = trainer.predict(module, datamodule=dm)
    finally:
        for log, level in zip(notices, levels):
            log.setLevel(level)
    rows = prediction_rows(dm.subjects, outputs, module.layout, regresses=module.head_options.age_loss == "mse")
    path = write_text(out / "predictions.csv", csv_text(rows))
    counts = {}
    for row in rows:
        counts[row["age_group"]] = counts.get(row["age_group"], 0) + 1
    groups = ", ".join(f"{n} in {g}" for g, n in sorted(counts.items()))
    partial = sum(1 for row in rows if row["without_data"])
    note = f"; {partial} with regions without data, left out of the head (column without_data)" if partial else ""
    print(f"{len(rows)} subjects predicted ({groups}){note}; predictions in {path}")
    return 0
