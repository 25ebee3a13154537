import math

import numpy as np
import pytest
import torch

from conftest import require_data
from torchskin.data import curet
from torchskin.fitting import fit


def _write_folder(tmp_path, rows=((0.5, math.pi, 0.5, 0.0), (0.3, 0.0, 0.6, 0.0), (0.0, 0.0, 0.2, 1.0)),
                  channels=False):
    table = "\n".join(f"{i + 1} {tv} {pv} {ti} {pi}" for i, (tv, pv, ti, pi) in enumerate(rows))
    (tmp_path / "table.txt").write_text(table + "\n")
    vals = np.arange(1, 2 * len(rows) + 1, dtype=float).reshape(2, len(rows)) / 10
    if channels:
        for j, c in enumerate("rgb"):
            (tmp_path / f"{c}brdf.dat").write_text(
                "\n".join(f"{s} " + " ".join(str(v * (j + 1)) for v in vals[s - 1]) for s in (1, 2)))
    else:
        (tmp_path / "abrdf.dat").write_text("\n".join(f"{s} " + " ".join(map(str, vals[s - 1])) for s in (1, 2)))
    (tmp_path / "samples.tsv").write_text("sample\tname\n1\tFelt\n2\tPolyester\n")
    return vals


def test_small_folder_gray_and_specular_from_geometry(tmp_path):
    vals = _write_folder(tmp_path)
    ds = curet.load(tmp_path)
    assert ds.channels == ("gray",) and ds.sample_ids == (1, 2) and ds.names[2] == "Polyester"
    assert ds.specular.tolist() == [True, False, False]
    m = ds.measurements()
    assert m.radiance.shape == (2, 1, 2)
    np.testing.assert_allclose(m.radiance[0, 0].numpy(), vals[0, 1:] * np.cos([0.6, 0.2]))
    assert float(ds.phi_s[1]) == pytest.approx(math.pi)   # φ_v − φ_i + π


def test_small_folder_per_channel(tmp_path):
    _write_folder(tmp_path, channels=True)
    ds = curet.load(tmp_path)
    assert ds.channels == ("r", "g", "b")
    m = ds.measurements(exclude_specular=False)
    assert m.radiance.shape == (2, 3, 3)
    torch.testing.assert_close(m.radiance[:, 2], 3 * m.radiance[:, 0])


def test_malformed_files_name_the_line(tmp_path):
    _write_folder(tmp_path)
    (tmp_path / "abrdf.dat").write_text("1 0.1 0.2 0.3\n2 0.1 0.2\n")
    with pytest.raises(ValueError, match=r"abrdf.dat:2"):
        curet.load(tmp_path)
    (tmp_path / "abrdf.dat").write_text("1 0.1 0.2 x\n")
    with pytest.raises(ValueError, match=r"abrdf.dat:1.*not a number"):
        curet.load(tmp_path)
    (tmp_path / "abrdf.dat").unlink()
    with pytest.raises(FileNotFoundError, match="abrdf.dat"):
        curet.load(tmp_path)
    (tmp_path / "rbrdf.dat").write_text("1 0.1 0.2 0.3\n")
    with pytest.raises(FileNotFoundError, match="gbrdf"):
        curet.load(tmp_path)
    with pytest.raises(FileNotFoundError, match="folder"):
        curet.load(tmp_path / "nope")


def test_real_curet_loads():
    root = require_data("curet", "abrdf.dat").parent
    ds = curet.load(root)
    assert len(ds.sample_ids) == 61
    assert ds.names[39] == "Human Skin" and ds.names[5] == "Leather"
    assert int(ds.specular.sum()) == 7
    m = ds.measurements(exclude_specular=True)
    assert m.radiance.shape == (61, 1, 198)
    assert 0 < int((m.radiance <= 0).sum()) < 100      # a few non-positive values...
    assert bool(m.valid.all())                         # ...kept as measurements (conventions: Fit metrics)


def test_real_curet_sanity_anchor():
    """The new Exponential model gives Δ_RMS ≈ 0.46 for Felt and ≈ 0.21 for Sponge (conventions: Fit metrics)."""
    root = require_data("curet", "abrdf.dat").parent
    ds = curet.load(root)
    res = fit("absorptive-exponential", ds.measurements(samples=[1, 21]), normalization="max")
    felt, sponge = res.delta_rms[:, 0].tolist()
    assert felt == pytest.approx(0.46, abs=0.01)
    assert sponge == pytest.approx(0.21, abs=0.01)
