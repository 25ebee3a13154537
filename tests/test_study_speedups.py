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


def _channel_scene(batch: int = 2, size: int = 24):
    """Normals of a sphere-like bump per subject, a region map and three channel models of one kind."""
    import torch

    from torchskin.models import build_model

    ys, xs = torch.meshgrid(torch.linspace(-1, 1, size), torch.linspace(-1, 1, size), indexing="ij")
    r2 = (xs ** 2 + ys ** 2).clamp(max=0.95)
    n = torch.stack([xs, ys, (1 - r2).sqrt()]) * (xs ** 2 + ys ** 2 < 0.95)
    normals = torch.stack([n * (1 + 0.1 * b) for b in range(batch)])
    normals = normals / torch.linalg.vector_norm(normals, dim=1, keepdim=True).clamp_min(1e-12)
    head = (xs ** 2 + ys ** 2 < 0.9).expand(batch, 1, size, size).clone()
    labels = ((xs > 0).long() + 2 * (ys > 0).long()).expand(batch, size, size) + 4 * torch.arange(batch)[:, None, None]
    models = []
    for c in range(3):
        m = build_model("absorptive-exponential", batch_shape=(4 * batch,), dtype=torch.float32)
        m.set(slope=torch.linspace(0.2, 0.6, 4 * batch) + 0.05 * c, beta=torch.full((4 * batch,), 0.6 - 0.1 * c),
              absorption=torch.linspace(0.1, 0.5, 4 * batch))
        models.append(m)
    albedo = torch.rand(batch, 3, size, size, generator=torch.Generator().manual_seed(1))
    return normals, head, labels, models, albedo


def test_render_with_a_model_per_channel_is_each_channel_rendered_apart():
    import torch

    from torchskin.capture import Flash, LightStage, Materials, render_capture

    normals, head, labels, models, albedo = _channel_scene()
    stage = LightStage.dome(flash_offset=(0.0, 0.0))
    together = render_capture(stage, normals, albedo, head,
                              materials=Materials(model=models, regions=labels, specular=None),
                              flash=Flash(falloff=0.02))
    for c, m in enumerate(models):
        alone = render_capture(stage, normals, albedo[:, c:c + 1], head,
                               materials=Materials(model=m, regions=labels, specular=None), flash=Flash(falloff=0.02))
        for name, img in alone.images.items():
            assert torch.equal(together.images[name][:, c:c + 1], img), (name, c)
    assert together.truth["params"]["slope"].shape == (8, 3)


def test_render_refuses_a_model_list_that_does_not_match_the_channels():
    from torchskin.capture import LightStage, Materials, render_capture
    from torchskin.models import build_model

    normals, head, labels, models, albedo = _channel_scene()
    with pytest.raises(ValueError, match="model: one model per channel needs 3 models"):
        render_capture(LightStage.dome(), normals, albedo, head,
                       materials=Materials(model=models[:2], regions=labels, specular=None))
    other = build_model("rh-gaussian", batch_shape=(8,), dtype=normals.dtype)
    with pytest.raises(ValueError, match="must be of one kind"):
        render_capture(LightStage.dome(), normals, albedo, head,
                       materials=Materials(model=[models[0], models[1], other], regions=labels, specular=None))


def test_invert_flow_checks_its_flow_once_and_gives_the_checked_answer():
    import torch

    from torchskin.capture.motion import invert_flow, motion_flow
    from torchskin.geometry.warp import warp

    flow = motion_flow("nonrigid", 2.0, 2, 20, 24, torch.Generator().manual_seed(0))
    g = -flow
    for _ in range(40):
        g = -warp(flow, g)                         # every step checked
    assert torch.equal(invert_flow(flow), g)
    bad = flow.clone()
    bad[0, 0, 3, 3] = float("nan")
    with pytest.raises(ValueError, match="flow"):
        invert_flow(bad)
