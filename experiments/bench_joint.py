"""Joint physics + age training against the two-stage pipeline, paired, on planted, null and confounded cohorts.

    python experiments/bench_joint.py [--subjects 48] [--splits 10] [--seeds 3] [--epochs 30] [--threads 1]
                                      [--out out/bench_joint]

Every cohort is the synthetic Table 5.1 cohort (``synthetic_cohort``, rendered once per seed of
``--seeds``): ``planted`` with slope rising 0.05 per decade, ``null`` with no age effect, and
``beta`` with β rising 0.05 per decade, a parameter the fits trade against the slope and the
absorption. For each of ``--splits`` seeded subject-level, age-stratified splits (60/20/20), the
same test subjects are classified into the study's age groups (conventions: Faces and age) by
  - SVC:       the face study's pipeline (``torchskin.studies.age.classification.svm``: StandardScaler +
               linear SVC, class_weight="balanced") on the fitted slope, β, absorption of every
               region × channel, for reference;
  - two-stage: the joint module's head at its optimum on those fitted features (an L2-penalised,
               class-balanced multinomial logistic regression on the standardized features), which
               is where joint training starts (step 0);
  - joint:     JointAgeModule (its defaults: λ = 1e-3, the Mahalanobis anchor and χ² fidelity to the
               fit, the head solved again after every epoch, the epoch kept by the validation
               subjects' age loss), whose held-out physics is that same rendering fit;
  - population: the ``population`` head (a class-conditional Gaussian over every curve's parameters with a
               subject effect and the fits' errors, solved by maximum likelihood) on the same fits, at its
               start and after joint training with the same defaults.
Balanced accuracy (chance = 1/number of groups present) is printed per cohort, mean ± sd over the
seeds × splits, with the paired differences joint − two-stage, population (joint) − two-stage and
joint − SVC over the same splits:
their mean and a 95 % t-interval (the splits of one cohort share subjects, so that interval is a rough
guide, not exact); for population (joint) − two-stage also the interval with the cohorts as the units
(a t-interval over the per-cohort means of the differences, which does not assume the splits
independent). Then how far joint training took the physics: the share of splits whose selected
epoch is the start (0), the median over the training subjects' determined parameters of |p − p̂|/σ̂ (σ̂ the
fit's standard errors), the training curves' mean render RMS over the fit's (1 = the fit), and the
share of test subjects whose predicted group changed; and the wall times per split.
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

COLUMNS = ("seed", "svc", "two_stage", "joint", "population", "population_joint", "start_kept", "moved", "rms_ratio",
           "changed", "fit_s", "joint_s", "population_joint_s")


def moved(module: JointAgeModule, index: torch.Tensor) -> float:
    """The median over the determined parameters of subjects ``index`` of |p − p̂|/σ̂, the module's
    physics against its fit. A median, because a fit that ends on a bound of its range reports a
    σ̂ orders of magnitude below the others', which would swamp a mean."""
    params = module.physics.physical(index)
    with torch.no_grad():
        p = torch.stack([params[n] for n in module.anchor_names()], -1)
        w = module.anchor_weight[index]
        return float(((p - module.anchor_value[index]) * w)[w > 0].abs().median())


def population_split(dm: FaceCurvesDataModule, seed: int, epochs: int) -> dict[str, float]:
    """The population head's balanced accuracies on one split: at its start (the fit and the head's
    maximum likelihood) and after joint training."""
    y, te = dm.tensors["group"].numpy(), dm.test_index.numpy()
    pl.seed_everything(seed, verbose=False)
    module = JointAgeModule(head="population")
    module.build(dm.tensors, dm.train_index, dm.regions, dm.channels)
    start = balanced_accuracy_score(y[te], module.predict_groups(dm.test_index).numpy())
    t = time.perf_counter()
    pl.Trainer(**{**TRAINER_DEFAULTS, "max_epochs": epochs}).fit(module, dm)
    return {"population": start, "population_joint": balanced_accuracy_score(y[te], module.predict_groups(dm.test_index).numpy()),
            "population_joint_s": time.perf_counter() - t}


def one_split(curves, seed: int, epochs: int) -> dict[str, float]:
    """The SVC, two-stage and joint balanced accuracies of one split (and the population head's), and how
    joint training moved."""
    dm = FaceCurvesDataModule(loading={"seed": seed})
    dm.load_curves(curves)
    pl.seed_everything(seed, verbose=False)
    module = JointAgeModule()
    t = time.perf_counter()
    module.build(dm.tensors, dm.train_index, dm.regions, dm.channels)     # the fit and the two-stage head
    with torch.no_grad():
        X = module.raw_features(torch.arange(dm.tensors["radiance"].shape[0])).numpy()
    y = dm.tensors["group"].numpy()
    tr, te = dm.train_index.numpy(), dm.test_index.numpy()
    start = module.predict_groups(dm.test_index).numpy()
    t_fit = time.perf_counter() - t
    svc = svm(class_weight="balanced", seed=seed).fit(X[tr], y[tr])
    t = time.perf_counter()
    trainer = pl.Trainer(**{**TRAINER_DEFAULTS, "max_epochs": epochs})
    trainer.fit(module, dm)                    # built already: training starts from the two-stage answer
    joint = module.predict_groups(dm.test_index).numpy()
    t_joint = time.perf_counter() - t
    return {"svc": balanced_accuracy_score(y[te], svc.predict(X[te])), "two_stage": balanced_accuracy_score(y[te], start),
            "joint": balanced_accuracy_score(y[te], joint), "start_kept": float(module.selected_epoch == 0),
            "moved": moved(module, dm.train_index),
            "rms_ratio": module.render_rms_ratio(dm.tensors, dm.train_index),
            "changed": float((joint != start).mean()), "fit_s": t_fit, "joint_s": t_joint,
            **population_split(dm, seed, epochs)}


COHORTS = (("planted", 0.05), ("null", 0.0), ("beta", {"beta": 0.05}))


def paired(differences: np.ndarray) -> tuple[float, float, float]:
    """Mean of the paired differences and its 95 % t-interval."""
    from scipy import stats

    n = differences.size
    half = stats.t.ppf(0.975, n - 1) * differences.std(ddof=1) / np.sqrt(n) if n > 1 else float("nan")
    return float(differences.mean()), float(differences.mean() - half), float(differences.mean() + half)


def by_cohort(differences: np.ndarray, seeds: np.ndarray) -> tuple[float, float, float]:
    """:func:`paired` over the per-cohort means of ``differences``: the cohorts (``seeds``) as the units."""
    return paired(np.array([differences[seeds == s].mean() for s in np.unique(seeds)]))


def cohort_rows(name: str, effect, args) -> list[dict]:
    """One :func:`one_split` row per seed × split of cohort ``name``."""
    rows = []
    for seed in range(args.seeds):
        folder = Path(args.out) / f"{name}-seed{seed}"
        if not (folder / "subjects.csv").is_file():
            options = CohortOptions(subjects=args.subjects, age_effect=effect, size=args.size, seed=seed)
            synthetic_cohort(folder, options, progress=False)
        curves = extract_curves(load_dataset(folder), progress=False)
        rows += [{"seed": seed, **one_split(curves, 100 * seed + split, args.epochs)} for split in range(args.splits)]
    return rows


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
          f"{args.seeds} cohorts × {args.splits} splits each, {args.epochs} epochs")
    print()
    print("| cohort | SVC | two-stage | joint | population | population, joint | joint − two-stage (paired) | 95 % interval "
          "| population, joint − two-stage | 95 % interval | 95 % interval, cohorts as units | joint − SVC | 95 % interval |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    moves = []
    for name, effect in COHORTS:
        rows = cohort_rows(name, effect, args)
        c = {k: np.array([r[k] for r in rows]) for k in COLUMNS}
        cells = [f"{c[k].mean():.3f} ± {c[k].std():.3f}" for k in ("svc", "two_stage", "joint", "population",
                                                                  "population_joint")]
        for new, base in (("joint", "two_stage"), ("population_joint", "two_stage"), ("joint", "svc")):
            mean, lo, hi = paired(c[new] - c[base])
            cells += [f"{mean:+.3f}", f"[{lo:+.3f}, {hi:+.3f}]"]
            if new == "population_joint":
                _, lo, hi = by_cohort(c[new] - c[base], c["seed"])
                cells.append(f"[{lo:+.3f}, {hi:+.3f}]")
        print(f"| {name} | " + " | ".join(cells) + " |")
        moves.append(f"| {name} | {c['start_kept'].mean():.2f} | {np.median(c['moved']):.3f} | {c['rms_ratio'].mean():.4f} "
                     f"| {c['changed'].mean():.3f} | {c['fit_s'].mean():.2f} | {c['joint_s'].mean():.2f} "
                     f"| {c['population_joint_s'].mean():.2f} |")
    print()
    print("| cohort | start kept (share of splits) | moved, median \\|p − p̂\\|/σ̂ | render RMS / fit's | test predictions changed "
          "| fit + two-stage s | joint s | population, joint s |")
    print("|---|---|---|---|---|---|---|---|")
    print("\n".join(moves))
    print()
    print("chance (4 groups, balanced accuracy) = 0.25")
    return 0


if __name__ == "__main__":
    from results_docs import run_with_docs  # --write-docs: this run's tables onto docs/results.md

    raise SystemExit(run_with_docs(main, "bench_joint"))
