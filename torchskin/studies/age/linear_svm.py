"""The classification's linear SVM and its splits, without scikit-learn's per-call input checks.

The permutation tests refit a linear SVM thousands of times on a few hundred curves, where
scikit-learn's input validation costs several times the solver. These functions run the same
steps on arrays already checked, bit for bit:

- :func:`svm_predict`: ``Pipeline([StandardScaler(), SVC(kernel="linear", ...)])`` fitted and
  predicting (:func:`~torchskin.studies.age.classification.svm`), through the same LIBSVM solver;
- :func:`grouped_folds`: ``StratifiedGroupKFold(k, shuffle=True, random_state=seed).split``;
- :func:`holdout`: ``train_test_split(…, test_size, random_state=seed)``'s indices.

``tests/test_study_speedups.py`` holds each one to its scikit-learn counterpart.
"""
from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
from sklearn.svm import _libsvm

# SVC's defaults (C, tolerance, kernel cache in MB) and LIBSVM's C-SVC solver
_C, _TOL, _CACHE_MB, _C_SVC = 1.0, 1e-3, 200, 0
_EPS = np.finfo(np.float64).eps


def standardize(train: np.ndarray, *others: np.ndarray) -> list[np.ndarray]:
    """``StandardScaler().fit(train)`` applied to ``train`` and each of ``others`` (all ``(n, features)``
    float64): the mean and the two-pass variance of ``train``, near-constant features scaled by 1."""
    n = float(train.shape[0])
    total = np.sum(train, axis=0)
    mean = (0.0 + total) / n          # StandardScaler's running sum starts at 0 (a -0 sum becomes 0)
    centered = train - mean
    correction = np.sum(centered, axis=0)
    var = (np.sum(centered * centered, axis=0) - correction ** 2 / n) / n
    scale = np.sqrt(var)
    scale[var <= n * _EPS * var + (n * mean * _EPS) ** 2] = 1.0
    return [(x - mean) / scale for x in (train, *others)]


@lru_cache(maxsize=64)
def _libsvm_seed(seed: int) -> int:
    """The seed ``SVC.fit`` hands LIBSVM for ``random_state=seed``."""
    return int(np.random.RandomState(seed).randint(np.iinfo("i").max))


def svm_predict(train: np.ndarray, labels: np.ndarray, test: np.ndarray, *, balanced: bool = False,
                seed: int = 0) -> np.ndarray:
    """Labels ``(m,)`` of ``test`` ``(m, features)`` from a linear SVM on standardized ``train``
    ``(n, features)`` with integer ``labels`` ``(n,)`` of two classes: what
    ``svm(class_weight="balanced" if balanced else None, seed=seed).fit(train, labels).predict(test)`` gives."""
    classes, encoded = np.unique(labels, return_inverse=True)
    if classes.size != 2:
        raise ValueError(f"labels: expected two classes, got {classes.size}")
    counts = np.bincount(encoded).astype(np.float64)
    weights = np.sum(counts) / (classes.size * counts) if balanced else np.ones(classes.size)
    train, test = standardize(np.asarray(train, dtype=np.float64), np.asarray(test, dtype=np.float64))
    _libsvm.set_verbosity_wrap(0)         # LIBSVM's log is global: SVC sets it at every fit
    model = _libsvm.fit(np.ascontiguousarray(train), encoded.astype(np.float64), svm_type=_C_SVC,
                        sample_weight=np.empty(0), class_weight=weights, kernel="linear", C=_C, nu=0.0,
                        probability=False, degree=3, shrinking=True, tol=_TOL, cache_size=_CACHE_MB, coef0=0.0,
                        gamma=1.0, epsilon=0.0, max_iter=-1, random_seed=_libsvm_seed(seed))
    support, vectors, n_support, dual, intercept, prob_a, prob_b = model[:7]
    index = _libsvm.predict(np.ascontiguousarray(test), support, vectors, n_support, dual, intercept, prob_a, prob_b,
                            svm_type=_C_SVC, kernel="linear", degree=3, coef0=0.0, gamma=1.0, cache_size=_CACHE_MB)
    return classes.take(np.asarray(index, dtype=np.intp))


def majority_predict(labels: np.ndarray, size: int) -> np.ndarray:
    """``DummyClassifier(strategy="most_frequent")`` trained on integer ``labels``: ``size`` copies of
    the most frequent label (the smallest on a tie)."""
    return np.full(size, np.bincount(labels).argmax())


def _best_fold(fold_counts: np.ndarray, class_counts: np.ndarray, group_counts: np.ndarray) -> int:
    """The fold a group joins: the one whose classes' spread over the folds stays smallest with it,
    the one with fewer samples among (nearly) equal spreads, the first among equals."""
    k, classes = fold_counts.shape
    trial = np.repeat(fold_counts[None], k, axis=0)
    trial[np.arange(k), np.arange(k)] += group_counts
    trial = trial / class_counts.reshape(1, 1, -1)
    # np.std over the folds and np.mean over the classes, step by step (the same sums in the same order)
    centered = trial - trial.sum(axis=1, keepdims=True) / k
    spread = (np.sqrt((centered * centered).sum(axis=1) / k).sum(axis=-1) / classes).tolist()
    samples = fold_counts.sum(axis=1).tolist()
    best, low, fewest = 0, math.inf, math.inf
    for i, value in enumerate(spread):
        close = value == low or (math.isfinite(low) and abs(value - low) <= 1e-8 + 1e-5 * abs(low))
        if value < low or (close and samples[i] < fewest):
            best, low, fewest = i, value, samples[i]
    return best


def grouped_folds(labels: np.ndarray, groups: np.ndarray, folds: int, seed: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """``(train, test)`` sample indices of ``StratifiedGroupKFold(folds, shuffle=True, random_state=seed)``
    over integer ``labels`` ``(n,)`` and ``groups`` ``(n,)``: the shuffled groups, the most
    one-sided first, each joined to the fold that keeps the class proportions most even."""
    _, label_index, class_counts = np.unique(labels, return_inverse=True, return_counts=True)
    _, group_index, group_sizes = np.unique(groups, return_inverse=True, return_counts=True)
    per_group = np.zeros((group_sizes.size, class_counts.size))
    np.add.at(per_group, (group_index, label_index), 1)
    order = np.arange(group_sizes.size)
    np.random.RandomState(seed).shuffle(order)
    per_group = per_group[order]
    inverse = np.empty_like(order)
    inverse[order] = np.arange(order.size)
    group_index = inverse[group_index]
    fold_counts = np.zeros((folds, class_counts.size))
    fold_of = np.empty(group_sizes.size, dtype=np.intp)
    for g in np.argsort(-np.std(per_group, axis=1), kind="stable"):
        best = _best_fold(fold_counts, class_counts, per_group[g])
        fold_counts[best] += per_group[g]
        fold_of[g] = best
    sample_fold = fold_of[group_index]
    samples = np.arange(labels.shape[0])
    return [(samples[sample_fold != i], samples[sample_fold == i]) for i in range(folds)]


@lru_cache(maxsize=256)
def _holdout(samples: int, test_size: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    n_test = math.ceil(test_size * samples)
    order = np.random.RandomState(seed).permutation(samples)
    order.flags.writeable = False                # shared by every caller of the same split
    return order[n_test:], order[:n_test]


def holdout(samples: int, test_size: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """``(train, test)`` indices (read-only) of ``train_test_split`` over ``samples`` rows with a
    ``test_size`` fraction held out and ``random_state=seed``."""
    return _holdout(int(samples), float(test_size), int(seed))
