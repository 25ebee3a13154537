"""The age study's fast paths give the answers of the straightforward ones they replace."""
import warnings

import numpy as np
import pytest
from sklearn.dummy import DummyClassifier
from sklearn.model_selection import StratifiedGroupKFold, train_test_split

from torchskin.studies.age import classification
from torchskin.studies.age.linear_svm import grouped_folds, holdout, majority_predict, standardize, svm_predict


def _curves(seed: int, subjects: int = 30, features: int = 3):
    """Rows of (subject, region) curves: four regions a subject (some dropped), two classes per subject."""
    rng = np.random.default_rng(seed)
    groups = np.repeat(np.arange(subjects), 4)
    groups = groups[rng.random(groups.size) > 0.15]
    label = (rng.random(subjects) < 0.35 + 0.3 * rng.random()).astype(int)
    label[:3], label[3:6] = 0, 1
    y = label[groups]
    X = rng.normal(size=(groups.size, features)) + 0.6 * y[:, None]
    return X, y, groups


@pytest.mark.parametrize("seed", range(6))
def test_standardize_is_standard_scaler(seed):
    from sklearn.preprocessing import StandardScaler

    X, _, _ = _curves(seed, features=4)
    X[:, 1] = 0.3                       # a constant feature: scaled by 1
    X[:, 2] *= 1e6
    other = X[::3] + 0.5
    scaler = StandardScaler().fit(X)
    ours = standardize(X, other)
    assert np.array_equal(ours[0], scaler.transform(X))
    assert np.array_equal(ours[1], scaler.transform(other))


@pytest.mark.parametrize("seed", range(12))
@pytest.mark.parametrize("balanced", [False, True])
def test_svm_predict_is_the_pipeline(seed, balanced):
    X, y, _ = _curves(seed, features=1 + seed % 4)
    train, test = holdout(len(y), 0.3, seed)
    pipe = classification.svm(class_weight="balanced" if balanced else None, seed=seed).fit(X[train], y[train])
    expected = pipe.predict(X[test])
    got = svm_predict(X[train], y[train], X[test], balanced=balanced, seed=seed)
    assert got.dtype == expected.dtype and np.array_equal(got, expected)
    # and on the training rows, where the margin puts many points near the boundary
    assert np.array_equal(svm_predict(X[train], y[train], X[train], balanced=balanced, seed=seed),
                          pipe.predict(X[train]))


def test_svm_predict_refuses_one_class():
    with pytest.raises(ValueError, match="labels: expected two classes, got 1"):
        svm_predict(np.zeros((4, 1)), np.zeros(4, int), np.zeros((2, 1)))


def test_majority_predict_is_the_dummy():
    for labels in ([0, 1, 1], [1, 0, 0, 1], [1, 1]):
        labels = np.asarray(labels)
        dummy = DummyClassifier(strategy="most_frequent").fit(np.zeros((labels.size, 1)), labels)
        assert np.array_equal(majority_predict(labels, 5), dummy.predict(np.zeros((5, 1))))


@pytest.mark.parametrize("seed", range(20))
def test_grouped_folds_are_stratified_group_kfold(seed):
    X, y, groups = _curves(seed, subjects=20 + seed)
    k = 2 + seed % 5
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)      # scikit-learn's "least populated class" warning
        expected = list(StratifiedGroupKFold(k, shuffle=True, random_state=seed).split(X, y, groups))
    got = grouped_folds(y, groups, k, seed)
    assert len(got) == len(expected)
    for (a_train, a_test), (b_train, b_test) in zip(got, expected):
        assert np.array_equal(a_train, b_train) and np.array_equal(a_test, b_test)


def test_grouped_folds_with_permuted_labels_break_ties_alike():
    # every subject with four curves and balanced classes: many folds tie on the spread
    groups = np.repeat(np.arange(20), 4)
    rng = np.random.default_rng(0)
    for trial in range(10):
        y = rng.permutation(np.repeat([0, 1], 10))[groups]
        expected = list(StratifiedGroupKFold(5, shuffle=True, random_state=trial).split(groups, y, groups))
        for (a, b), (c, d) in zip(grouped_folds(y, groups, 5, trial), expected):
            assert np.array_equal(a, c) and np.array_equal(b, d)


@pytest.mark.parametrize("n, size", [(10, 0.1), (37, 0.1), (120, 0.25), (5, 0.5)])
def test_holdout_is_train_test_split(n, size):
    rows = np.arange(n)
    for seed in range(5):
        expected_train, expected_test = train_test_split(rows, test_size=size, random_state=seed)
        train, test = holdout(n, size, seed)
        assert np.array_equal(train, expected_train) and np.array_equal(test, expected_test)
