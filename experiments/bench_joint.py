"""Joint physics + age training against the scikit-learn pipeline, paired, on planted, null and confounded cohorts.

    python experiments/bench_joint.py [--subjects 48] [--splits 10] [--seeds 3] [--epochs 30] [--threads 1]
                                      [--out out/bench_joint]

Every cohort is the synthetic Table 5.1 cohort (``synthetic_cohort``, rendered once per seed of
``--seeds``): ``planted`` with slope rising 0.05 per decade, ``null`` with no age effect, and
``beta`` with β rising 0.05 per decade, a parameter the fits trade against the slope and the
absorption. For each of ``--splits`` seeded subject-level, age-stratified splits (60/20/20), the
same test subjects are
classified into the study's age groups (conventions: Faces and age) by
  - sklearn: the face study's pipeline (``torchskin.studies.age.classification.svm``: StandardScaler +
    linear SVC, class_weight="balanced") on the fitted slope, β,
    absorption of every region × channel (the rendering fit the joint module starts from),
  - joint:   JointAgeModule (its defaults: linear head, λ = 1e-3, 30 epochs), whose held-out physics is
    that same rendering fit.
Balanced accuracy (chance = 1/number of groups present) is printed per cohort, mean ± sd over the
seeds × splits, with the paired difference joint − sklearn over the same splits: its mean and a
95 % t-interval (the splits of one cohort share subjects, so the interval is a rough guide, not
exact), and the wall times; the baseline runs in the same process.
"""
from __future__ import annotations

import logging
import time
import warnings
from pathlib import Path

import numpy as np
import pytorch_lightning as pl
import torch
from sklearn.metrics import balanced_accuracy_score

from bench_options import experiment_parser
from torchskin.faces import CohortOptions, extract_curves, load_dataset, synthetic_cohort
from torchskin.studies.age.classification import svm
from torchskin.training import FaceCurvesDataModule, JointAgeModule
from torchskin.training.run import TRAINER_DEFAULTS


def one_split(curves, seed: int, epochs: int, **module_options) -> tuple[float, float, float, float]:
    dm = FaceCurvesDataModule(seed=seed)
    dm.load_curves(curves)
    pl.seed_everything(seed, verbose=False)
    module = JointAgeModule(**module_options)
    t = time.perf_counter()
    module.build(dm.tensors, dm.train_index, dm.regions, dm.channels)
    with torch.no_grad():
        X = module.raw_features(torch.arange(dm.tensors["radiance"].shape[0])).numpy()
    y = dm.tensors["group"].numpy()
    tr, te = dm.train_index.numpy(), dm.test_index.numpy()
    svc = svm(class_weight="balanced", seed=seed).fit(X[tr], y[tr])
    sk = balanced_accuracy_score(y[te], svc.predict(X[te]))
    t_sk = time.perf_counter() - t
    t = time.perf_counter()
    trainer = pl.Trainer(**{**TRAINER_DEFAULTS, "max_epochs": epochs})
    module.physics = None                 # let setup() build it exactly as in training
    trainer.fit(module, dm)
    joint = balanced_accuracy_score(y[te], module.predict_groups(dm.test_index).numpy())
    return sk, joint, t_sk, time.perf_counter() - t


COHORTS = (("planted", 0.05), ("null", 0.0), ("beta", {"beta": 0.05}))


def paired(differences: np.ndarray) -> tuple[float, float, float]:
    """Mean of the paired differences and its 95 % t-interval."""
    from scipy import stats

    n = differences.size
    half = stats.t.ppf(0.975, n - 1) * differences.std(ddof=1) / np.sqrt(n) if n > 1 else float("nan")
    return float(differences.mean()), float(differences.mean() - half), float(differences.mean() + half)


def cohort_rows(name: str, effect, args) -> list[tuple]:
    """One (sklearn, joint, sklearn s, joint s) row per seed × split of cohort ``name``, and the render time."""
    rows, t_render = [], 0.0
    for seed in range(args.seeds):
        t = time.perf_counter()
        folder = Path(args.out) / f"{name}-seed{seed}"
        if not (folder / "subjects.csv").is_file():
            options = CohortOptions(subjects=args.subjects, age_effect=effect, size=args.size, seed=seed)
            synthetic_cohort(folder, options, progress=False)
        curves = extract_curves(load_dataset(folder), progress=False)
        t_render += time.perf_counter() - t
        rows += [one_split(curves, 100 * seed + split, args.epochs) for split in range(args.splits)]
    return rows, t_render


def main(argv=None) -> int:
    parser = experiment_parser(__doc__, subjects=(48, "cohort size, Table 5.1's"), splits=(10, "seeded splits per cohort"),
                               seeds=(3, "cohorts rendered per kind (their seeds)"),
                               epochs=(30, "joint training epochs"), size=(64, "image height of the rendered cohort"),
                               out=("out/bench_joint", "where the cohorts are rendered"))
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    warnings.filterwarnings("ignore", message=".*(does not have many workers|y_pred contains classes|LeafSpec).*")
    logging.getLogger("pytorch_lightning").setLevel(logging.WARNING)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, {args.subjects} subjects, "
          f"{args.seeds} cohorts × {args.splits} splits each")
    print()
    print("| cohort | sklearn SVC | joint | joint − sklearn (paired) | 95 % interval | render s | sklearn s | joint s |")
    print("|---|---|---|---|---|---|---|---|")
    for name, effect in COHORTS:
        rows, t_render = cohort_rows(name, effect, args)
        sk, joint, t_sk, t_joint = (np.array(c) for c in zip(*rows))
        mean, lo, hi = paired(joint - sk)
        print(f"| {name} | {sk.mean():.3f} ± {sk.std():.3f} | {joint.mean():.3f} ± {joint.std():.3f} | {mean:+.3f} "
              f"| [{lo:+.3f}, {hi:+.3f}] | {t_render:.1f} | {t_sk.mean():.2f} | {t_joint.mean():.2f} |")
    print()
    print("chance (4 groups, balanced accuracy) = 0.25")
    return 0


if __name__ == "__main__":
    from results_docs import run_with_docs  # --write-docs: this run's tables onto docs/results.md

    raise SystemExit(run_with_docs(main, "bench_joint"))
