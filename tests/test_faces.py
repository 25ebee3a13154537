"""The face study's data side: dataset format, synthetic cohort, regions, curves."""
import csv
import math

import pytest
import torch

from conftest import require_data
from torchskin.faces import (REGION_LABELS, REGION_NAMES, CohortOptions, DatasetError, FaceCurveOptions, FaceCurves,
                             FaceNotFoundError, automatic_regions, extract_curves, load_dataset, region_iou, resolve_detector,
                             synthetic_cohort, table_5_1_cohort, write_dataset)
from torchskin.faces.age_groups import AGE_GROUPS, AGE_RANGES, age_group
from torchskin.faces.synthetic import OLDEST_AGE
from torchskin.protocol import TABLE_5_1_AGES, TABLE_5_1_SKIN
from torchskin.measurements import Measurements


@pytest.fixture(scope="module")
def cohort(tmp_path_factory):
    root = tmp_path_factory.mktemp("cohort") / "data"
    return synthetic_cohort(root, CohortOptions(subjects=5, size=96, seed=3), progress=False)


def test_table_5_1_counts():
    rows = table_5_1_cohort()
    assert len(rows) == 48 and len({r["subject"] for r in rows}) == 48
    for gender, counts in TABLE_5_1_AGES.items():
        got = [sum(r["gender"] == gender and lo <= r["age"] <= (hi or OLDEST_AGE) for r in rows) for lo, hi in AGE_RANGES]
        assert tuple(got) == counts
        # every drawn age lands in its group under the study's mapping (conventions: Faces and age)
        labels = age_group([r["age"] for r in rows if r["gender"] == gender]).tolist()
        assert tuple(labels.count(a) for a in AGE_GROUPS) == counts
    for skin, (m, mc, f, fc) in TABLE_5_1_SKIN.items():
        def n(g, c):
            return sum(r["skin_type"] == skin and r["gender"] == g and r["cosmetics"] == c for r in rows)
        assert (n("M", "no"), n("M", "yes"), n("F", "no"), n("F", "yes")) == (m, mc, f, fc)
    assert len(table_5_1_cohort(10)) == 10


@pytest.mark.slow
def test_cohort_layout_and_truth(cohort):
    ds = load_dataset(cohort)
    assert len(ds) == 5 and ds.ages.dtype == torch.float64
    assert set(ds.covariates) >= {"gender", "skin_type", "cosmetics"}
    frames = ds.load(ds.subjects[0])
    assert set(frames.images) >= {"X", "Y", "Z", "Xc", "Yc", "Zc", "C", "flash_cross"}
    assert frames.normals.shape == (3, 96, 96) and frames.mask.dtype == torch.bool
    assert set(frames.regions.unique().tolist()) == {0, 1, 2, 3, 4}
    truth = list(csv.DictReader(open(cohort / "truth.csv")))
    assert len(truth) == 5 * 4 * 3
    assert {"slope", "beta", "absorption", "n", "model", "region", "channel"} <= set(truth[0])
    # planted parameters sit inside the study's fitting ranges (conventions: Faces and age)
    assert all(0.01 <= float(t["slope"]) <= 2 and 0.01 <= float(t["beta"]) <= 1 and 0 <= float(t["absorption"]) <= 1
               for t in truth)


def test_curves_end_to_end(cohort):
    ds = load_dataset(cohort)
    fc = extract_curves(ds, progress=False)
    assert isinstance(fc, FaceCurves) and isinstance(fc.measurements, Measurements)
    assert fc.measurements.batch_shape == (5, 4, 3) and fc.measurements.num_angles == 35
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


# ---- the dataset format ---------------------------------------------------------------------------------------------

def _row(sid, age=30, **kw):
    return {"subject": sid, "age": age, "gender": "F", "skin_type": 3, "cosmetics": "no", **kw}


def _frames(H=12, W=10, seed=0):
    g = torch.Generator().manual_seed(seed)
    n = torch.zeros(3, H, W)
    n[2] = 1
    out = {k: torch.rand(3, H, W, generator=g) for k in ("X", "Y", "Z", "Xc", "Yc", "Zc", "C", "flash_cross")}
    out["normals"] = n
    out["mask"] = torch.ones(1, H, W, dtype=torch.bool)
    out["regions"] = torch.randint(0, 5, (H, W), generator=g)
    return out


# 8 bit is stored sRGB-encoded: a code step is up to 2.27/255 of linear light (the curve's slope at 1)
@pytest.mark.parametrize("bits,tol", [(8, 2.27 / 255), (16, 1 / 65535), ("npy", 1e-12)])
def test_write_load_round_trip(tmp_path, bits, tol):
    fr = {"a": _frames(), "b": _frames(seed=1)}
    root = write_dataset(tmp_path / "d", [_row("a", 25, site="x"), _row("b", 52.5, site="y")], fr, bits=bits,
                         flash_direction=(0.05, 0.0, 1.0))
    ds = load_dataset(root)
    assert ds.subjects == ("a", "b") and ds.ages.tolist() == [25.0, 52.5]
    assert ds.covariates["site"] == ["x", "y"] and ds.covariates["skin_type"] == [3, 3]
    assert abs(float(ds.flash_direction.norm()) - 1) < 1e-12 and float(ds.flash_direction[0]) > 0
    got = ds.load("b")
    for k in ("X", "flash_cross"):
        assert got.images[k].shape == (3, 12, 10)
        assert float((got.images[k] - fr["b"][k]).abs().max()) <= tol / 2 + 1e-7
    assert torch.equal(got.regions, fr["b"]["regions"]) and bool(got.mask.all())
    torch.testing.assert_close(got.normals, fr["b"]["normals"], atol=2 * tol + 1e-6, rtol=0)
    if bits == 8:   # the normals are codes, stored linearly: one code step
        torch.testing.assert_close(got.normals, fr["b"]["normals"], atol=2 / 255 + 1e-6, rtol=0)


def test_tiff_and_gray_frames(tmp_path):
    import cv2
    import numpy as np

    root = write_dataset(tmp_path / "d", [_row("a")], {"a": _frames()})
    img = (np.random.default_rng(0).random((12, 10)) * 65535).astype(np.uint16)
    (root / "a" / "flash_cross.png").unlink()
    assert cv2.imwrite(str(root / "a" / "flash_cross.tiff"), img)
    got = load_dataset(root).load("a")
    assert got.images["flash_cross"].shape == (1, 12, 10)
    torch.testing.assert_close(got.images["flash_cross"][0].double(), torch.from_numpy(img / 65535.0), atol=1e-6,
                               rtol=0)


def test_write_is_atomic_and_refuses_to_clobber(tmp_path):
    with pytest.raises(ValueError, match="unknown name"):
        write_dataset(tmp_path / "d", [_row("a")], {"a": {"flash_cross": torch.rand(3, 4, 4), "albedo": torch.rand(3, 4, 4)}})
    assert not (tmp_path / "d").exists() and list(tmp_path.iterdir()) == []
    write_dataset(tmp_path / "d", [_row("a")], {"a": _frames()})
    with pytest.raises(FileExistsError):
        write_dataset(tmp_path / "d", [_row("a")], {"a": _frames()})
    write_dataset(tmp_path / "d", [_row("z")], {"z": _frames()}, overwrite=True)
    assert load_dataset(tmp_path / "d").subjects == ("z",)


@pytest.fixture()
def good(tmp_path):
    return write_dataset(tmp_path / "d", [_row("a"), _row("b"), _row("c")],
                         {s: _frames(seed=i) for i, s in enumerate("abc")})


def _edit_csv(root, old, new):
    p = root / "subjects.csv"
    p.write_text(p.read_text().replace(old, new, 1))


def test_bad_age_names_subject_and_line(good):
    _edit_csv(good, "b,30", "b,abc")
    with pytest.raises(DatasetError, match=r"subject 'b'.*subjects.csv.*line 3: age 'abc' is not a number") as e:
        load_dataset(good)
    assert e.value.subject == "b" and e.value.file.name == "subjects.csv"
    ds = load_dataset(good, on_error="skip")
    assert ds.subjects == ("a", "c") and ds.skipped[0][0] == "b" and "abc" in ds.skipped[0][1]


def test_missing_frame(good):
    (good / "c" / "flash_cross.png").unlink()
    with pytest.raises(DatasetError, match=r"subject 'c'.*missing frame 'flash_cross'"):
        load_dataset(good)
    (good / "c" / "normals.png").unlink()
    (good / "c" / "X.png").rename(good / "c" / "flash_cross.png")
    with pytest.raises(DatasetError, match=r"subject 'c'.*missing gradient frame\(s\) X"):
        load_dataset(good)


def test_corrupt_png(good):
    path = good / "a" / "Zc.png"
    path.write_bytes(path.read_bytes()[:60])
    with pytest.raises(DatasetError, match=r"subject 'a'.*Zc.png: not a readable image"):
        load_dataset(good)
    assert load_dataset(good, on_error="skip").subjects == ("b", "c")


def test_size_mismatch(good):
    import cv2
    import numpy as np

    cv2.imwrite(str(good / "b" / "Y.png"), np.zeros((6, 10), np.uint8))
    with pytest.raises(DatasetError, match=r"subject 'b'.*Y.png: size \(6, 10\) does not match"):
        load_dataset(good)


def test_rows_and_folders_must_match(good):
    import shutil

    shutil.copytree(good / "a", good / "stray")
    with pytest.raises(DatasetError, match=r"subject 'stray'.*folder has no row"):
        load_dataset(good)
    shutil.rmtree(good / "stray")
    shutil.rmtree(good / "c")
    with pytest.raises(DatasetError, match=r"subject 'c'.*listed in subjects.csv but there is no folder"):
        load_dataset(good)


def test_duplicate_ids_and_bad_columns(good):
    _edit_csv(good, "c,30", "a,30")
    with pytest.raises(DatasetError, match=r"duplicate subject id 'a' on lines 2 and 4"):
        load_dataset(good, on_error="skip")
    (good / "subjects.csv").write_text("subject,age\na,3\n")
    with pytest.raises(DatasetError, match="missing column"):
        load_dataset(good)
    with pytest.raises(DatasetError, match="missing subjects.csv"):
        load_dataset(good / "a")


def test_bad_values_in_csv_and_yaml(good):
    _edit_csv(good, "a,30,F", "a,30,X")
    with pytest.raises(DatasetError, match="gender 'X'"):
        load_dataset(good)
    _edit_csv(good, "a,30,X,3", "a,30,F,9")
    with pytest.raises(DatasetError, match="skin_type 9"):
        load_dataset(good)
    _edit_csv(good, "a,30,F,9", "a,30,F,3")
    (good / "dataset.yaml").write_text("flash_direction: [0, 1]\n")
    with pytest.raises(DatasetError, match="flash_direction"):
        load_dataset(good)


def test_regions_file_labels_checked(good):
    import cv2
    import numpy as np

    cv2.imwrite(str(good / "a" / "regions.png"), np.full((12, 10), 7, np.uint8))
    with pytest.raises(DatasetError, match=r"regions.png: region labels must lie in 0…4"):
        load_dataset(good)


# ---- regions and curves -------------------------------------------------------------------------------------------

def _copy(cohort, tmp_path, drop_regions=True):
    import shutil

    root = tmp_path / "copy"
    shutil.copytree(cohort, root)
    if drop_regions:
        for p in root.glob("*/regions.png"):
            p.unlink()
    return root


def test_automatic_regions_overlap_truth(cohort):
    ds = load_dataset(cohort)
    worst = {name: 1.0 for name in REGION_NAMES}
    for frames in ds:
        r = automatic_regions(frames.images["flash_cross"], frames.normals, frames.mask, subject=frames.subject)
        assert r.source == resolve_detector() and r.notes == ()
        for name, iou in region_iou(r.labels, frames.regions).items():
            worst[name] = min(worst[name], iou)
    # measured (5 subjects, 96 px): worst IoU 0.87, 0.77, 0.80, 0.77 (forehead, cheeks, nose)
    assert all(v >= 0.6 for v in worst.values()), worst


def test_no_face_and_tiny_region_are_named_skips(cohort, tmp_path):
    import cv2
    import numpy as np

    root = _copy(cohort, tmp_path)
    ds = load_dataset(root)
    blank, tiny = ds.subjects[1], ds.subjects[2]
    cv2.imwrite(str(root / blank / "flash_cross.png"), np.full((96, 96, 3), 30000, np.uint16))
    # keep the true regions but shrink the nose to 10 pixels
    regions = cv2.imread(str(cohort / tiny / "regions.png"), cv2.IMREAD_UNCHANGED)
    nose = np.argwhere(regions == REGION_LABELS["nose"])
    regions[regions == REGION_LABELS["nose"]] = 0
    regions[tuple(nose[:10].T)] = REGION_LABELS["nose"]
    cv2.imwrite(str(root / tiny / "regions.png"), regions)
    ds = load_dataset(root)
    with pytest.raises(FaceNotFoundError, match=rf"subject '{blank}'.*flash_cross.png: .* found no face"):
        f = ds.load(blank)
        automatic_regions(f.images["flash_cross"], f.normals, f.mask, subject=blank, file=f.files["flash_cross"])
    fc = extract_curves(ds, progress=False)
    assert blank not in fc.subjects and len(fc.subjects) == 4
    by = {(s.subject, s.region): s.reason for s in fc.skipped}
    assert "no face" in by[(blank, None)] and "flash_cross.png" in by[(blank, None)]
    assert "10 usable pixels" in by[(tiny, "nose")]
    i, r = fc.subjects.index(tiny), REGION_NAMES.index("nose")
    assert not bool(fc.usable[i, r]) and int(fc.usable.sum()) == 4 * 4 - 1
    assert bool(torch.isnan(fc.measurements.radiance[i, r]).all()) and float(fc.measurements.weight[i, r].sum()) == 0
    assert fc.face_regions[tiny].source == "file" and fc.face_regions[ds.subjects[0]].source == resolve_detector()


def test_curves_follow_the_planted_model(cohort):
    """Bin means divided by the planted model's radiance are flat along each curve (only the
    albedo × exposure scale, noise and the 2 % flash fall-off remain)."""
    from torchskin.models import build_model

    ds = load_dataset(cohort)
    fc = extract_curves(ds, progress=False)
    truth = list(csv.DictReader(open(cohort / "truth.csv")))
    m = fc.measurements
    S, R, C = m.batch_shape
    vals = {p: torch.zeros(S, R, C, dtype=torch.float64) for p in ("slope", "beta", "absorption", "n")}
    for t in truth:
        idx = fc.subjects.index(t["subject"]), fc.regions.index(t["region"]), fc.channels.index(t["channel"])
        for p in vals:
            vals[p][idx] = float(t[p])
    model = build_model("absorptive-exponential", batch_shape=(S, R, C), dtype=torch.float64, **vals)
    ratio = m.radiance / model(*m.angles()).detach()
    spread = (ratio.nanquantile(0.9, dim=-1) - ratio.nanquantile(0.1, dim=-1)) / ratio.nanmedian(dim=-1).values
    # measured (5 subjects, 96 px): median 0.7 %, worst 3.2 % (the nose's few pixels)
    assert float(spread.median()) < 0.02 and float(spread.max()) < 0.1


def test_pixels_mode_and_gradient_normals(tmp_path):
    root = synthetic_cohort(tmp_path / "d", CohortOptions(subjects=2, size=64, seed=1, motion=None),
                            write_normals=False, progress=False)
    ds = load_dataset(root)
    assert ds.load(0).normals is None
    # the frames are still (motion=None): alignment is left out here to keep the test fast
    fc = extract_curves(ds, FaceCurveOptions(mode="pixels", pixels=50, align=False), progress=False)
    m = fc.measurements
    assert m.radiance.shape == (2, 4, 3, 50) and fc.bin_edges_deg is None
    # a region with fewer pixels than asked keeps them all; the rest of its curve is padding of zero weight
    finite = torch.isfinite(m.radiance)
    assert torch.equal(finite.sum(-1), fc.counts.sum(-1)[:, :, None].expand(2, 4, 3).long())
    assert bool((m.weight[~finite] == 0).all()) and torch.equal(fc.usable, fc.counts.sum(-1) >= 20)
    # at 64 px the dome-biased gradient normals may leave a nose below 20 pixels: then it is a named skip
    assert {(s.subject, s.region) for s in fc.skipped} == {(fc.subjects[i], fc.regions[r])
                                                           for i, r in torch.nonzero(~fc.usable).tolist()}
    assert float(m.theta_i.max()) <= math.radians(70) + 1e-9
    with pytest.raises(ValueError, match="mode"):
        extract_curves(ds, FaceCurveOptions(mode="rings"))
    with pytest.raises(KeyError, match="nobody"):
        extract_curves(ds, subjects=["nobody"])


def test_age_effect_is_planted_and_null_cohort_has_none(tmp_path):
    import numpy as np

    from torchskin.faces.synthetic import skin_parameters

    row = _row("s", 25)
    older = dict(row, age=45)
    a = skin_parameters("absorptive-exponential", row, {"slope": 0.05}, 0.15, torch.Generator().manual_seed(0))
    b = skin_parameters("absorptive-exponential", older, {"slope": 0.05}, 0.15, torch.Generator().manual_seed(0))
    torch.testing.assert_close(b["slope"] - a["slope"], torch.full_like(a["slope"], 0.1))
    torch.testing.assert_close(b["absorption"], a["absorption"])
    cream = skin_parameters("absorptive-exponential", dict(row, cosmetics="yes"), {}, 0.2,
                            torch.Generator().manual_seed(0))
    plain = skin_parameters("absorptive-exponential", row, {}, 0.2, torch.Generator().manual_seed(0))
    torch.testing.assert_close(cream["slope"], plain["slope"] * 0.8)
    rows = table_5_1_cohort()
    ages = np.array([r["age"] for r in rows], float)

    def r_slope(k):
        g = torch.Generator().manual_seed(0)
        s = [float(skin_parameters("absorptive-exponential", r, {"slope": k}, 0.15, g)["slope"].mean()) for r in rows]
        return np.corrcoef(ages, s)[0, 1]

    assert r_slope(0.02) > 0.5 and abs(r_slope(0.0)) < 0.3


def test_yale_b02_as_one_real_subject(tmp_path):
    """64 images → Woodham normals → the frontal image as the flash frame → Haar regions → curves.
    Woodham normals are Lambert-consistent by construction, so this checks the plumbing, not skin."""
    import numpy as np

    from torchskin.capture import photometric_stereo
    from torchskin.data.photometric import load_yale

    root = require_data("yaleB02", "yaleB02_P00A+000E+00.pgm").parent
    ys = load_yale(root, torch.float64)
    n, _, valid = photometric_stereo(ys.images[None], ys.lights, shadow=0.05, highlight=0.99)
    flash = ys.images[ys.names.index("yaleB02_P00A+000E+00")]
    row = {"subject": "yaleB02", "age": 30, "gender": "M", "skin_type": 3, "cosmetics": "no"}
    data = write_dataset(tmp_path / "yale", [row], {"yaleB02": {"flash_cross": flash, "normals": n[0], "mask": valid[0]}})
    fc = extract_curves(load_dataset(data), progress=False)
    assert fc.channels == ("gray",) and fc.skipped == [] and fc.face_regions["yaleB02"].source == resolve_detector()
    counts = fc.counts[0].sum(-1)
    assert bool((counts > 500).all()), counts     # measured 2480, 1671, 1669, 779 pixels
    r = fc.face_regions["yaleB02"]
    rows = {name: torch.nonzero(r.labels == REGION_LABELS[name])[:, 0].double().mean() for name in REGION_NAMES}
    cols = {name: torch.nonzero(r.labels == REGION_LABELS[name])[:, 1].double().mean() for name in REGION_NAMES}
    assert rows["forehead"] < rows["nose"] and cols["left_cheek"] < cols["nose"] < cols["right_cheek"]
    for name in REGION_NAMES:
        theta, rad = fc.curve("yaleB02", name, "gray")
        # Lambert-consistent normals: radiance follows cos θ (measured r = 0.90–0.97)
        assert np.corrcoef(torch.cos(torch.deg2rad(theta)).numpy(), rad.numpy())[0, 1] > 0.8


def test_yale_face_cohort(tmp_path):
    data = require_data("yaleB02", "yaleB02_P00A+000E+00.pgm").parent.parent
    root = synthetic_cohort(tmp_path / "y", CohortOptions(subjects=2, face="yaleB02", size=64, motion=None),
                            data_root=data, progress=False)
    fc = extract_curves(load_dataset(root), progress=False)
    assert fc.measurements.batch_shape == (2, 4, 3) and bool(fc.usable.all())
    with pytest.raises(FileNotFoundError, match="yaleB02"):
        synthetic_cohort(tmp_path / "z", CohortOptions(subjects=1, face="yaleB02"), data_root=tmp_path, progress=False)


def test_shared_bin_centers_and_off_axis_flash(cohort, tmp_path):
    ds = load_dataset(cohort)
    mean = extract_curves(ds, progress=False)
    center = extract_curves(ds, FaceCurveOptions(bin_angle="center"), progress=False)
    m = center.measurements
    assert m.shared_angles and m.theta_i.shape == (35,)
    torch.testing.assert_close(m.theta_i, torch.deg2rad(torch.arange(35, dtype=torch.float64) * 2 + 1))
    torch.testing.assert_close(m.radiance, mean.measurements.radiance, equal_nan=True)
    # the bin means lie inside their bins
    t = mean.measurements.theta_i
    lo, hi = torch.deg2rad(torch.arange(35, dtype=torch.float64) * 2), torch.deg2rad(torch.arange(35) * 2.0 + 2)
    assert bool(((t >= lo - 1e-12) & (t <= hi + 1e-12)).all())
    root = _copy(cohort, tmp_path, drop_regions=False)
    (root / "dataset.yaml").write_text("flash_direction: [0.1, 0.0, 1.0]\n")
    off = extract_curves(load_dataset(root), progress=False).measurements
    assert not torch.equal(off.theta_i, off.theta_s)
    with pytest.raises(ValueError, match="bin_angle"):
        extract_curves(ds, FaceCurveOptions(mode="pixels", bin_angle="center"))


def test_cohort_arguments_checked(tmp_path):
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "photo.png").write_bytes(b"x")
    with pytest.raises(FileExistsError, match="not a synthetic cohort"):
        synthetic_cohort(tmp_path / "mine", CohortOptions(subjects=1), progress=False)
    assert (tmp_path / "mine" / "photo.png").exists()
    with pytest.raises(DatasetError, match="age 'old' is not a number"):
        synthetic_cohort(tmp_path / "c", rows=[_row("a", "old")], progress=False)
    with pytest.raises(ValueError, match="face"):
        synthetic_cohort(tmp_path / "c", CohortOptions(subjects=1, face="bust"), progress=False)
    with pytest.raises(ValueError, match="roughness parameter"):
        synthetic_cohort(tmp_path / "c", CohortOptions(subjects=1, model="lambertian"), progress=False)


@pytest.mark.slow
def test_unstored_normals_are_aligned_first(tmp_path):
    from torchskin.capture import angular_error
    from torchskin.faces import align_subject, subject_normals

    # the gradient frames moved by up to 3 px; the true normal map is read, then removed from the dataset
    root = synthetic_cohort(tmp_path / "d", CohortOptions(subjects=1, size=64, seed=1, motion_pixels=3.0),
                            progress=False)
    ds = load_dataset(root)
    truth = ds.load(0).normals
    (root / ds.subjects[0] / "normals.png").unlink()
    ds = load_dataset(root)
    frames = ds.load(0)
    assert frames.normals is None
    raw_n, raw_v = subject_normals(frames)
    # the normals alone: the flash step skipped (fast); complements come back gain-scaled
    al_n, al_v = subject_normals(align_subject(frames, flash="skip"))
    keep = (raw_v & al_v & (truth[2:3] > 0))[None]
    err_raw = angular_error(raw_n[None], truth[None], keep).mean()
    err_al = angular_error(al_n[None], truth[None], keep).mean()
    assert err_al < err_raw - 2, (float(err_raw), float(err_al))
    # the default ("auto") aligns here, flash frame included, and the curves come out
    fc = extract_curves(ds, progress=False)
    assert fc.subjects == ds.subjects and bool(fc.usable.any())
    assert not [s for s in fc.skipped if s.region is None]
    unaligned = extract_curves(ds, FaceCurveOptions(align=False), progress=False)
    assert not torch.equal(fc.counts, unaligned.counts)
    # a frame align_capture flags as failed is never used: the subject becomes a named skip
    # (here the flow alone, without its global start, cannot meet any E_align threshold)
    with pytest.raises(ValueError, match="no subject gave curves.*alignment failed for X"):
        strict = {"flash": "skip", "global_motion": None, "refine": 0, "max_error": 0.0}
        extract_curves(ds, FaceCurveOptions(align_options=strict), progress=False)
    with pytest.raises(ValueError, match="align"):
        extract_curves(ds, FaceCurveOptions(align="sometimes"))
    with pytest.raises(ValueError, match="mask"):
        extract_curves(ds, FaceCurveOptions(align_options={"mask": None}), progress=False)


def _one_subject():
    normals = torch.tensor([0.0, 0.0, 1.0]).view(3, 1, 1).expand(3, 8, 8)
    row = {"subject": "s0", "age": 20, "gender": "F", "skin_type": 3, "cosmetics": "no"}
    return [row], {"s0": {"flash_cross": torch.full((3, 8, 8), 0.25), "normals": normals}}


def test_written_dataset_has_the_umask_mode(tmp_path):
    import os

    old = os.umask(0o022)
    try:
        root = write_dataset(tmp_path / "d", *_one_subject())
    finally:
        os.umask(old)
    modes = [oct(p.stat().st_mode & 0o777) for p in (root, root / "s0")]
    print(modes)
    assert modes == ["0o755", "0o755"]


def test_a_killed_writers_leftovers_are_removed_and_a_live_ones_kept(tmp_path):
    import os
    import subprocess

    dead = subprocess.Popen(["true"])
    dead.wait()
    (tmp_path / f".d.{dead.pid}-x1").mkdir()          # a writer killed mid-write
    (tmp_path / f".d.{os.getpid()}-x2").mkdir()       # one still writing
    (tmp_path / "target").mkdir()
    (tmp_path / "d").symlink_to(tmp_path / "target")  # a symlinked dataset is replaced without a .d.old left
    write_dataset(tmp_path / "d", *_one_subject(), overwrite=True)
    left = sorted(p.name for p in tmp_path.iterdir())
    print(left)
    assert left == [f".d.{os.getpid()}-x2", "d", "target"]
    assert load_dataset(tmp_path / "d").subjects == ("s0",)


@pytest.mark.parametrize("options, match", [
    ({"min_bin_count": 0}, r"min_bin_count: expected a value ≥ 1, got 0"),
    ({"min_pixels": -3}, r"min_pixels: expected a value ≥ 1, got -3"),
    ({"bin_width_deg": 0.05}, r"bin_width_deg: expected a value in \[0.1, 45.0\], got 0.05"),
    ({"bin_width_deg": 30.0, "max_angle_deg": 20.0}, r"bin_width_deg: expected a value ≤ max_angle_deg \(20.0\)"),
    ({"max_angle_deg": float("nan")}, r"max_angle_deg: expected a finite number, got nan"),
    ({"weights": "count"}, r"weights: unknown 'count'; did you mean 'counts'"),
    ({"align": 1}, r"align: expected one of \['auto', True, False\], got 1"),
    ({"seed": -1}, r"seed: expected a value in \[0, 4294967295\], got -1"),
])
def test_curve_options_made_in_code_are_held_to_the_configs_ranges(options, match):
    with pytest.raises(ValueError, match=match):
        FaceCurveOptions(**options).check()


def test_cosmetics_smoothing_beyond_one_is_refused_by_the_config_and_the_run(tmp_path):
    from torchskin.config import check_fields

    with pytest.raises(ValueError, match=r"cosmetics_smoothing: expected a value in \[0.0, 1.0\], got 1.5"):
        check_fields(CohortOptions, {"cosmetics_smoothing": 1.5}, "c.yaml")
    with pytest.raises(ValueError, match=r"cosmetics_smoothing: expected a value in \[0, 1\], got 1.5"):
        synthetic_cohort(tmp_path / "c", CohortOptions(cosmetics_smoothing=1.5))
