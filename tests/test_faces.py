"""The face study's data side: dataset format, synthetic cohort, regions, curves."""
import csv
import math

import pytest
import torch

from torchskin.faces import (REGION_NAMES, DatasetError, FaceCurves, extract_curves, load_dataset, synthetic_cohort,
                             table_5_1_cohort, write_dataset)
from torchskin.faces.synthetic import TABLE_5_1_AGES, TABLE_5_1_SKIN, AGE_GROUPS
from torchskin.measurements import Measurements


@pytest.fixture(scope="module")
def cohort(tmp_path_factory):
    root = tmp_path_factory.mktemp("cohort") / "data"
    return synthetic_cohort(root, subjects=4, size=80, seed=3, progress=False)


def test_table_5_1_counts():
    rows = table_5_1_cohort()
    assert len(rows) == 48 and len({r["subject"] for r in rows}) == 48
    for gender, counts in TABLE_5_1_AGES.items():
        got = [sum(r["gender"] == gender and lo <= r["age"] <= hi for r in rows) for lo, hi in AGE_GROUPS]
        assert tuple(got) == counts
    for skin, (m, mc, f, fc) in TABLE_5_1_SKIN.items():
        def n(g, c):
            return sum(r["skin_type"] == skin and r["gender"] == g and r["cosmetics"] == c for r in rows)
        assert (n("M", "no"), n("M", "yes"), n("F", "no"), n("F", "yes")) == (m, mc, f, fc)
    assert len(table_5_1_cohort(10)) == 10


def test_cohort_layout_and_truth(cohort):
    ds = load_dataset(cohort)
    assert len(ds) == 4 and ds.ages.dtype == torch.float64
    assert set(ds.covariates) >= {"gender", "skin_type", "cosmetics"}
    frames = ds.load(ds.subjects[0])
    assert set(frames.images) >= {"X", "Y", "Z", "Xc", "Yc", "Zc", "C", "flash_cross"}
    assert frames.normals.shape == (3, 80, 80) and frames.mask.dtype == torch.bool
    assert set(frames.regions.unique().tolist()) == {0, 1, 2, 3, 4}
    truth = list(csv.DictReader(open(cohort / "truth.csv")))
    assert len(truth) == 4 * 4 * 3
    assert {"slope", "beta", "absorption", "n", "model", "region", "channel"} <= set(truth[0])
    # planted parameters sit inside SPEC §9's fitting ranges
    assert all(0.01 <= float(t["slope"]) <= 2 and 0.01 <= float(t["beta"]) <= 1 and 0 <= float(t["absorption"]) <= 1
               for t in truth)


def test_curves_end_to_end(cohort):
    ds = load_dataset(cohort)
    fc = extract_curves(ds, progress=False)
    assert isinstance(fc, FaceCurves) and isinstance(fc.measurements, Measurements)
    assert fc.measurements.batch_shape == (4, 4, 3) and fc.measurements.num_angles == 35
    assert fc.regions == REGION_NAMES and fc.channels == ("R", "G", "B")
    assert fc.subjects == ds.subjects and torch.equal(fc.ages, ds.ages)
    assert bool(fc.usable.all()) and fc.skipped == []
    m = fc.measurements
    assert float(m.theta_i.max()) <= math.radians(70) + 1e-9
    assert torch.equal(m.theta_i, m.theta_s) and bool((m.phi_s == math.pi).all())
    # empty bins are NaN with zero weight; filled ones have a positive weight
    empty = ~torch.isfinite(m.radiance)
    assert bool((m.weight[empty] == 0).all()) and bool((m.weight[~empty] > 0).all())
    assert bool((fc.counts.sum(-1) >= 20).all())
