"""Age from fitted parameters: the thesis's classification protocol and an honest one (conventions: Faces and age).

(a) The thesis's (§5.6, Tables 5.9–5.15): samples are (subject, region) curves, age groups are
    paired (20 v 30 … 40 v 50), an SVM is trained on a random 90 % and scored by plain accuracy
    on the other 10 %. Regions of one subject land on both sides, and with the cohort's class
    imbalance the majority-class guess already scores about as much.
(b) The honest one: every region of a subject on one side (``StratifiedGroupKFold``), balanced
    class weights, balanced accuracy with its spread over folds beside the majority-class
    baseline, and a permutation p-value; plus age regression (SVR, ridge) leave-one-subject-out
    against predicting the mean age.

Every model is a scikit-learn ``Pipeline`` (``StandardScaler`` + estimator) with fixed seeds; the SVMs
and their splits run through :mod:`~torchskin.studies.age.linear_svm` (the same solver and splits
without the per-call input checks).
"""
from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np
from sklearn.compose import TransformedTargetRegressor
from sklearn.dummy import DummyRegressor
from sklearn.linear_model import Ridge
from sklearn.model_selection import LeaveOneGroupOut, cross_val_predict
from sklearn.pipeline import Pipeline
from sklearn.preprocessing import StandardScaler
from sklearn.svm import SVC, SVR

from ...faces.age_groups import age_group
from ...models import study_policy
from ...protocol import AGE_GROUP_PAIRS, DEFAULT_FEATURES
from .fits import CohortFits
from .linear_svm import grouped_folds, holdout, majority_predict, svm_predict
from .results import Classification, ClassificationRow, HonestFeatures

# ``excluded``: the honest protocol's parameters left out as not identifiable, each with its reason
COLUMNS = tuple(f.name for f in fields(ClassificationRow))


@dataclass
class FeatureSet:
    """Rows are (subject, region) curves: ``X`` ``(samples, features)``, with each row's age and
    subject index (``groups``); ``names`` are ``parameter:channel``."""

    X: np.ndarray
    ages: np.ndarray
    groups: np.ndarray
    names: tuple[str, ...]
    regions: tuple[str, ...]

    @property
    def label(self) -> str:
        return f"{','.join(self.names)}@{','.join(self.regions)}"


def study_parameter(model: str, name: str) -> str:
    """``name`` as ``model`` calls it: ``slope`` stands for the model's roughness parameter."""
    return (study_policy(model).roughness or "slope") if name == "slope" else name


def feature_set(fits: CohortFits, model: str, parameters=DEFAULT_FEATURES, regions=None, channels=None,
                ages=None) -> FeatureSet:
    """Features of ``model``'s fits: the chosen parameters (``slope`` stands for the model's
    roughness) that its fit determined, of the chosen regions and channels. Rows with a failed
    fit are dropped, and so are features that are constant (at one bound in every fit).
    """
    if ages is None:
        raise ValueError("ages: expected one age per subject")
    ages = np.asarray(ages, dtype=float).ravel()
    if ages.size != len(fits.subjects):
        raise ValueError(f"ages: expected {len(fits.subjects)} values, got {ages.size}")
    regions = tuple(regions or fits.regions)
    channels = tuple(channels or fits.channels)
    for kind, chosen, known in (("regions", regions, fits.regions), ("channels", channels, fits.channels)):
        bad = [x for x in chosen if x not in known]
        if bad:
            raise ValueError(f"{kind}: unknown {bad}; expected some of {known}")
    fitted = fits.fitted_parameters(model)
    params = []
    for p in (study_parameter(model, q) for q in parameters):
        if p in fitted and p not in params:
            params.append(p)
    ri = [fits.regions.index(r) for r in regions]
    ci = [fits.channels.index(c) for c in channels]
    cols, names = [], []
    for p in params:
        v = fits.values(model, p)[:, ri][:, :, ci]                 # (S, R', C')
        for k, c in enumerate(channels):
            cols.append(v[:, :, k].reshape(-1))
            names.append(f"{p}:{c}")
    S = len(fits.subjects)
    X = np.stack(cols, -1) if cols else np.zeros((S * len(ri), 0))
    groups = np.repeat(np.arange(S), len(ri))
    keep = np.isfinite(X).all(-1)
    X = X[keep]
    # a parameter at the same bound in every fit carries no information: leave it out
    informative = np.ptp(X, axis=0) > 0 if X.shape[0] else np.zeros(X.shape[1], bool)
    names = [n for n, ok in zip(names, informative) if ok]
    return FeatureSet(X[:, informative], np.repeat(ages, len(ri))[keep], groups[keep], tuple(names), regions)


def svm(class_weight=None, seed: int = 0) -> Pipeline:
    """Standardized features into a linear SVM (MATLAB's ``fitcsvm`` default kernel, as the thesis used)."""
    return Pipeline([("scale", StandardScaler()),
                     ("svm", SVC(kernel="linear", class_weight=class_weight, random_state=seed))])


def _pair(fs: FeatureSet, pair) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    g = age_group(fs.ages)
    sel = np.isin(g, pair)
    return fs.X[sel], (g[sel] == pair[1]).astype(int), fs.groups[sel]


def task_name(pair) -> str:
    return f"{pair[0]}v{pair[1]}"


def thesis_protocol(fs: FeatureSet, pairs=AGE_GROUP_PAIRS, repeats: int = 10, test_size: float = 0.1,
                    seed: int = 0) -> list[dict]:
    """The thesis's protocol: per age-group pair, a random ``test_size`` hold-out of the curves
    (subjects not kept together), an SVM, plain accuracy; averaged over ``repeats`` seeded
    splits, and over the pairs (task ``mean``, the thesis's "average accuracy").

    Each row carries the majority-class accuracy on the same test sets as its baseline.
    """
    rows, accs, bases = [], [], []
    for pair in pairs:
        X, y, _ = _pair(fs, pair)
        if len(np.unique(y)) < 2 or X.shape[1] == 0:
            continue
        acc, base = [], []
        for rep in range(repeats):
            train, test = holdout(len(y), test_size, seed + rep)
            ytr, yte = y[train], y[test]
            if len(np.unique(ytr)) < 2:
                continue
            acc.append(float(np.mean(svm_predict(X[train], ytr, X[test], seed=seed) == yte)))
            majority = np.bincount(ytr).argmax()
            base.append(float(np.mean(yte == majority)))
        if acc:
            rows.append({"protocol": "thesis", "task": task_name(pair), "metric": "accuracy",
                         "value": float(np.mean(acc)), "baseline": float(np.mean(base)), "p_permutation": None})
            accs.append(np.mean(acc))
            bases.append(np.mean(base))
    if accs:
        rows.append({"protocol": "thesis", "task": "mean", "metric": "accuracy", "value": float(np.mean(accs)),
                     "baseline": float(np.mean(bases)), "p_permutation": None})
    return rows


def _balanced_accuracy(y_true: np.ndarray, y_pred: np.ndarray) -> float:
    """Mean recall over the classes present in ``y_true`` (``balanced_accuracy_score`` without its
    input validation, which dominates the permutation test's time)."""
    classes = np.unique(y_true)
    return float(np.mean([np.mean(y_pred[y_true == c] == c) for c in classes]))


def _grouped_scores(X, y, groups, folds: int, seed: int, *, majority: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Per-fold balanced accuracy and accuracy under ``StratifiedGroupKFold`` of the balanced linear
    SVM (:func:`svm` with ``class_weight="balanced"``), or with ``majority`` of the majority-class guess."""
    bal, acc = [], []
    for train, test in grouped_folds(y, groups, folds, seed):
        if not majority:
            pred = svm_predict(X[train], y[train], X[test], balanced=True, seed=seed)
        else:
            pred = majority_predict(y[train], len(test))
        bal.append(_balanced_accuracy(y[test], pred))
        acc.append(float(np.mean(pred == y[test])))
    return np.asarray(bal), np.asarray(acc)


def honest_classification(fs: FeatureSet, pair, folds: int = 5, permutations: int = 199, seed: int = 0,
                          stop_after: int | None = 10) -> dict | None:
    """Group-aware classification of one age-group pair.

    The permutation test shuffles the labels **between subjects** (every region of a subject
    keeps one label) and repeats the whole grouped cross-validation. scikit-learn's
    ``permutation_test_score(groups=...)`` is not used: it shuffles labels *within* each group,
    which for labels constant per subject leaves them unchanged, so its null would equal the score.
    With ``stop_after = h`` the test stops once h permuted scores reach the observed one and
    reports p = h / permutations done (Besag & Clifford's sequential p-value, 1991): a clearly
    null task costs ~2h permutations instead of all of them; otherwise p = (1 + #{null ≥ score}) / (1 + n).

    Returns:
        ``folds`` (the number used: at most the smaller class's subject count),
        ``balanced_accuracy`` (per fold), ``accuracy`` (per fold), ``baseline_balanced_accuracy``,
        ``baseline_accuracy`` (majority class, same folds), ``p_permutation``, ``null`` (the
        permuted mean balanced accuracies), ``subjects`` per class; None when a class has fewer
        than 2 subjects.
    """
    X, y, groups = _pair(fs, pair)
    subjects, first = np.unique(groups, return_index=True)
    subject_label = y[first]
    per_class = np.bincount(subject_label, minlength=2)
    k = int(min(folds, per_class.min()))
    if k < 2 or X.shape[1] == 0:
        return None
    bal, acc = _grouped_scores(X, y, groups, k, seed)
    base_bal, base_acc = _grouped_scores(X, y, groups, k, seed, majority=True)
    rng = np.random.default_rng(seed)
    position = np.searchsorted(subjects, groups)
    observed = bal.mean() - 1e-12
    null, hits, p = [], 0, float("nan")
    for _ in range(permutations):
        y_perm = rng.permutation(subject_label)[position]
        null.append(_grouped_scores(X, y_perm, groups, k, seed)[0].mean())
        hits += null[-1] >= observed
        if stop_after and hits >= stop_after:
            p = hits / len(null)
            break
    else:
        if permutations:
            p = (1 + hits) / (1 + permutations)
    return {"folds": k, "balanced_accuracy": bal, "accuracy": acc, "baseline_balanced_accuracy": base_bal,
            "baseline_accuracy": base_acc, "p_permutation": float(p), "null": np.asarray(null),
            "subjects": per_class.tolist()}


def honest_rows(fs: FeatureSet, pairs=AGE_GROUP_PAIRS, folds: int = 5, permutations: int = 199, seed: int = 0,
                stop_after: int | None = 10) -> list[dict]:
    """:func:`honest_classification` for every pair, as ``classification.csv`` rows (model/features left out)."""
    rows = []
    for pair in pairs:
        res = honest_classification(fs, pair, folds, permutations, seed, stop_after)
        if res is None:
            continue
        t = task_name(pair)
        bal, acc = res["balanced_accuracy"], res["accuracy"]
        rows += [
            {"protocol": "honest", "task": t, "metric": "balanced_accuracy", "value": float(bal.mean()),
             "baseline": float(res["baseline_balanced_accuracy"].mean()), "p_permutation": res["p_permutation"]},
            {"protocol": "honest", "task": t, "metric": "balanced_accuracy_std", "value": float(bal.std(ddof=1)),
             "baseline": float(res["baseline_balanced_accuracy"].std(ddof=1)), "p_permutation": None},
            {"protocol": "honest", "task": t, "metric": "accuracy", "value": float(acc.mean()),
             "baseline": float(res["baseline_accuracy"].mean()), "p_permutation": None},
        ]
        rows += [{"protocol": "honest", "task": t, "metric": f"balanced_accuracy_fold{i + 1}", "value": float(b),
                  "baseline": float(res["baseline_balanced_accuracy"][i]), "p_permutation": None}
                 for i, b in enumerate(bal)]
    return rows


def regressors() -> dict:
    """Age regressors: an RBF SVR on standardized features and target, and ridge regression
    (both deterministic)."""
    svr = TransformedTargetRegressor(Pipeline([("scale", StandardScaler()), ("svr", SVR())]),
                                     transformer=StandardScaler())
    ridge = Pipeline([("scale", StandardScaler()), ("ridge", Ridge(alpha=1.0))])
    return {"svr": svr, "ridge": ridge}


def age_regression(fs: FeatureSet) -> list[dict]:
    """Leave-one-subject-out age regression: MAE (years, over curves) of SVR and ridge against
    predicting the training subjects' mean age."""
    if fs.X.shape[1] == 0 or len(np.unique(fs.groups)) < 3:
        return []
    cv = LeaveOneGroupOut()
    base = cross_val_predict(DummyRegressor(strategy="mean"), fs.X, fs.ages, groups=fs.groups, cv=cv)
    base_mae = float(np.mean(np.abs(base - fs.ages)))
    rows = []
    for name, est in regressors().items():
        pred = cross_val_predict(est, fs.X, fs.ages, groups=fs.groups, cv=cv)
        rows.append({"protocol": "honest", "task": "age_regression", "metric": f"mae_{name}",
                     "value": float(np.mean(np.abs(pred - fs.ages))), "baseline": base_mae, "p_permutation": None})
    return rows


def honest_features(fits: CohortFits, model: str, wanted, ident: dict[str, dict]) -> HonestFeatures:
    """The honest protocol's features of ``model``: the ``wanted`` parameters (``slope`` stands for
    the model's roughness) that its fit determined and the data identify (``ident``:
    :func:`~torchskin.studies.age.identifiability.identifiability` of ``model``), and
    ``parameter: reason`` for each one left out."""
    chosen, excluded = [], []
    for p in (study_parameter(model, q) for q in wanted):
        if p in chosen or p not in fits.fitted_parameters(model):
            continue
        if ident[p]["identifiable"]:
            chosen.append(p)
        else:
            excluded.append(f"{p}: {ident[p]['reason']}")
    return HonestFeatures(tuple(chosen), tuple(excluded))


def _thesis_rows(fits: CohortFits, model: str, ages: np.ndarray, options: dict) -> list[ClassificationRow]:
    """The thesis's protocol on each single fitted parameter and channel of ``model``."""
    o, rows = options, []
    for p in fits.fitted_parameters(model):
        for ch in fits.channels:
            fs = feature_set(fits, model, (p,), channels=(ch,), ages=ages)
            if fs.names:
                rows += [ClassificationRow(model=model, features=f"{p}:{ch}", **row) for row in
                         thesis_protocol(fs, [tuple(q) for q in o["pairs"]], o["repeats"], o["test_size"], o["seed"])]
    return rows


def _honest_rows(fits: CohortFits, model: str, ages: np.ndarray, options: dict,
                 chosen: HonestFeatures) -> list[ClassificationRow]:
    """The honest protocol and the age regression on ``model``'s ``chosen`` features."""
    o = options
    fs = feature_set(fits, model, chosen.chosen, o["regions"], o["channels"], ages=ages)
    if not fs.names:
        return []
    rows = honest_rows(fs, [tuple(q) for q in o["pairs"]], o["folds"], o["permutations"], o["seed"], o["stop_after"])
    rows += age_regression(fs)
    return [ClassificationRow(model=model, features=fs.label, excluded=chosen.excluded, **row) for row in rows]


def classify(fits: CohortFits, ages: np.ndarray, options: dict, ident: dict[str, dict]) -> Classification:
    """Both protocols for every model with fitted parameters: the thesis's on each single parameter
    and channel (Tables 5.9–5.15), the honest one and age regression on the features the data
    identify.

    Args:
        fits: the cohort's fits.
        ages: one age per subject, ``(subjects,)``.
        options: the config's ``classification`` section.
        ident: ``{model: identifiability(fits, model)}``.
    """
    rows, features = [], {}
    for model in fits.models:
        if not fits.fitted_parameters(model):
            continue
        features[model] = honest_features(fits, model, options["parameters"], ident[model])
        rows += _thesis_rows(fits, model, ages, options)
        rows += _honest_rows(fits, model, ages, options, features[model])
    return Classification(rows, features)
