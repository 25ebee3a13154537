"""Per-pixel curves and parameter maps: the geometry of one pixel by hand, the samples left out, recovery
of planted maps, chunks, Ray equal to local, and the command's outputs (tiny captures)."""
import dataclasses
import importlib.util
import math

import numpy as np
import pytest
import torch

from torchskin import cli
from torchskin.capture.light_capture import LightCapture, write_light_capture
from torchskin.maps import CurveOptions, MapOptions, fit_maps, pixel_curves
from torchskin.maps.synthetic import render_light_capture, smooth_map, sphere_capture

MODEL = "absorptive-exponential"


def _one_pixel(normal, lights, values) -> LightCapture:
    lights = torch.tensor(lights, dtype=torch.float64)
    lights = lights / torch.linalg.vector_norm(lights, dim=1, keepdim=True)
    frames = torch.tensor(values, dtype=torch.float64).view(-1, 1, 1, 1)
    n = torch.tensor(normal, dtype=torch.float64).view(3, 1, 1)
    return LightCapture(frames, lights, torch.ones(1, 1, dtype=torch.bool), n, ("a",) * len(values), None)


def test_the_angles_of_one_pixel_match_a_hand_computation():
    # N = (0.6, 0, 0.8), L = (0, 0.6, 0.8), V = (0, 0, 1): N·L = 0.64, N·V = 0.8;
    # −L on the tangent plane: −L + 0.64 N = (0.384, −0.6, −0.288); V: V − 0.8 N = (−0.48, 0, 0.36);
    # their dot −0.288, lengths √0.5904 and 0.6
    cap = _one_pixel((0.6, 0.0, 0.8), [(0.0, 0.6, 0.8)], [0.3])
    c = pixel_curves(cap, cap.normals, torch.tensor([0]), CurveOptions(min_lights=1))
    assert float(c.theta_i) == pytest.approx(math.acos(0.64), abs=1e-12)
    assert float(c.theta_s) == pytest.approx(math.acos(0.8), abs=1e-12)
    assert float(c.phi_s) == pytest.approx(math.acos(-0.288 / (math.sqrt(0.5904) * 0.6)), abs=1e-12)
    assert float(c.radiance) == 0.3 and bool(c.usable)


def test_a_flat_pixel_lit_from_beside_the_camera_is_the_retro_plane():
    cap = _one_pixel((0.0, 0.0, 1.0), [(0.0, 0.0, 1.0)], [0.3])
    # a tilted normal seen head-on: the light beside the view gives θ_i = θ_s, φ_s = π
    tilted = torch.tensor([0.0, math.sin(0.4), math.cos(0.4)], dtype=torch.float64).view(3, 1, 1)
    c = pixel_curves(dataclasses.replace(cap, normals=tilted), tilted, torch.tensor([0]), CurveOptions(min_lights=1))
    assert float(c.theta_i) == pytest.approx(0.4) and float(c.theta_s) == pytest.approx(0.4)
    assert float(c.phi_s) == pytest.approx(math.pi)


def test_samples_below_the_horizon_saturated_or_shadowed_are_left_out_and_counted():
    lights = [(0, 0, 1), (0.6, 0, 0.8), (0, 0.6, 0.8), (-0.6, 0, 0.8), (1, 0, 0.03), (0, -0.6, 0.8), (0.5, 0.5, 0.7)]
    values = [0.5, 0.4, 0.4, 0.99, 0.02, 0.01, 0.35]        # light 4 near grazing, 3 saturated, 5 in a shadow
    cap = _one_pixel((0.0, 0.0, 1.0), lights, values)
    c = pixel_curves(cap, cap.normals, torch.tensor([0]))
    assert c.usable[0].tolist() == [True, True, True, False, False, False, True]
    assert c.counts() == {"total": 7, "usable": 4, "horizon": 1, "saturated": 1, "shadowed": 1}
    assert float(c.radiance[0, 3]) == 0.0 and float(c.theta_i[0, 4]) == 0.0      # left out: weight 0, angles in range
    maps = fit_maps(cap, MODEL, MapOptions(curves=CurveOptions(min_lights=5)))
    assert maps.status.tolist() == [[1]] and np.isnan(maps.params["slope"]).all()      # too few lights: no_data
    assert maps.counts["usable"] == 4


def test_saturation_is_judged_on_the_stored_values_and_radiance_divided_by_the_intensity():
    lights = [(0, 0, 1), (0.6, 0, 0.8), (0, 0.6, 0.8)]
    cap = dataclasses.replace(_one_pixel((0.0, 0.0, 1.0), lights, [0.4, 0.99, 0.6]),
                              intensity=torch.tensor([1.0, 2.0, 2.0], dtype=torch.float64))
    c = pixel_curves(cap, cap.normals, torch.tensor([0]), CurveOptions(min_lights=1))
    assert c.usable[0].tolist() == [True, False, True] and c.counts()["saturated"] == 1     # 0.99 stored
    assert c.radiance[0].tolist() == [0.4, 0.0, 0.3]


def test_a_normal_facing_away_from_the_camera_is_no_data():
    lights = [(0, 0, 1), (0.6, 0, 0.8), (0, 0.6, 0.8), (-0.6, 0, 0.8), (0.5, 0.5, 0.7), (0, -0.6, 0.8)]
    cap = _one_pixel((0.6, 0.0, -0.8), lights, [0.3] * 6)
    maps = fit_maps(cap, MODEL)
    assert maps.status.tolist() == [[1]] and maps.counts["total"] == 0
    assert np.isnan(maps.params["slope"]).all() and (maps.normals == 0).all()


@pytest.fixture(scope="module")
def sphere():
    return sphere_capture(size=24, lights=40, noise=0.01)


@pytest.fixture(scope="module")
def plain(sphere):
    torch.set_num_threads(1)
    return fit_maps(sphere[0], MODEL)


def _recovery(maps, planted):
    ok = maps.status == 0
    truth, got = planted["slope"].numpy()[ok], maps.params["slope"][ok]
    return np.corrcoef(truth, got)[0, 1], np.median(np.abs(got - truth)), np.median(maps.stderr["slope"][ok])


def test_planted_slope_maps_come_back_with_calibrated_errors(sphere, plain):
    r, error, stderr = _recovery(plain, sphere[1])
    print(f"plain: r = {r:.3f}, median |error| {error:.4f}, median stderr {stderr:.4f}")
    assert plain.status_counts() == {"ok": 448, "no_data": 0, "masked": 128}
    assert r >= 0.9                                  # measured 0.978
    assert error <= 1.5 * stderr                     # measured 0.83×
    assert plain.names == ("slope", "beta", "absorption") and "n" not in plain.params    # n held at 1.37


def test_planted_maps_on_a_real_shape_come_back():
    from conftest import require_data
    from torchskin.capture.stage import LightStage
    from torchskin.data.photometric import load_diligent_normals

    normals, mask = load_diligent_normals(require_data("diligent_normals", "cat"), torch.float64)
    normals, mask = normals[:, ::6, ::6], mask[0, ::6, ::6]
    flat = torch.ones_like(normals[0])
    planted = {"slope": smooth_map(mask, 0.2, 0.6), "beta": 0.7 * flat, "absorption": 0.3 * flat, "n": 1.37 * flat}
    cap = render_light_capture(normals, mask, LightStage.dome(count=40).led_directions, MODEL, planted, noise=0.01)
    r, error, stderr = _recovery(fit_maps(cap, MODEL), planted)
    pooled = _recovery(fit_maps(cap, MODEL, MapOptions(prior="pool")), planted)[0]
    print(f"DiLiGenT cat, every 6th pixel: r = {r:.3f}, error / stderr {error / stderr:.2f}, pooled r = {pooled:.3f}")
    assert r >= 0.9 and error <= 1.5 * stderr and pooled >= 0.97     # measured 0.961, 0.86, 0.994


def test_the_pooling_prior_trades_noise_for_resolution(sphere, plain):
    pooled = fit_maps(sphere[0], MODEL, MapOptions(prior="pool"))
    r, error, _ = _recovery(pooled, sphere[1])
    r0, error0, _ = _recovery(plain, sphere[1])
    print(f"pooled: r = {r:.3f} (plain {r0:.3f}), median |error| {error:.4f} (plain {error0:.4f})")
    assert r >= 0.97 and r > r0                      # measured 0.993 against 0.978
    # on this small sphere the map changes within a disc: the pooled values are smoother, not closer
    assert error < 2 * error0                        # measured 1.3×
    assert "radius 2" in pooled.prior and "Spatial prior" in pooled.report()


def test_chunks_do_not_change_the_maps(sphere, plain):
    chunked = fit_maps(sphere[0], MODEL, MapOptions(chunk=37))
    for name in plain.names:
        np.testing.assert_allclose(chunked.params[name], plain.params[name], rtol=1e-9, atol=1e-12)
    assert np.array_equal(chunked.status, plain.status) and chunked.counts == plain.counts


def test_without_normals_they_come_from_photometric_stereo():
    cap, _ = sphere_capture(size=12, lights=20, noise=0.0, model="lambertian")
    maps = fit_maps(dataclasses.replace(cap, normals=None), "oren-nayar")
    truth = cap.normals.permute(1, 2, 0).numpy()
    ok = maps.status == 0
    cos = (maps.normals[ok] * truth[ok]).sum(-1)
    assert ok.sum() == 112 and cos.min() > 1 - 1e-9
    assert np.nanmax(maps.params["roughness"][ok]) < 1e-3          # Lambertian: Oren–Nayar's σ = 0


@pytest.mark.slow
@pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason="ray is not installed (torchskin[distributed])")
def test_ray_gives_the_local_maps_bit_for_bit():
    import ray

    cap, _ = sphere_capture(size=10, lights=16, noise=0.01)
    options = MapOptions(chunk=20)
    local = fit_maps(cap, MODEL, options)
    try:
        remote = fit_maps(cap, MODEL, options, backend="ray", workers=2)
    finally:
        if ray.is_initialized():
            ray.shutdown()
    assert not ray.is_initialized()                # the local instance it started is shut down
    for key, value in local.arrays().items():
        assert np.array_equal(remote.arrays()[key], value, equal_nan=True), key


def test_the_command_writes_maps_figure_and_report(tmp_path, capsys):
    cap, _ = sphere_capture(size=10, lights=16, noise=0.01)
    folder = write_light_capture(tmp_path / "cap", cap.frames, cap.lights, cap.mask, cap.normals)
    out = tmp_path / "maps"
    argv = ["fit-maps", "--data", str(folder), "--out", str(out), "--quiet", "--fix", "n=1.4"]
    assert cli.main(argv) == 0, capsys.readouterr().err
    printed = capsys.readouterr().out
    assert "100 pixels" not in printed and "10 × 10 pixels" in printed
    with np.load(out / "maps.npz") as z:
        keys = set(z.files)
        assert keys == {"slope", "beta", "absorption", "slope_stderr", "beta_stderr", "absorption_stderr",
                        "delta_rms", "status", "normals", "mask"}
        assert z["slope"].shape == (10, 10) and z["normals"].shape == (10, 10, 3)
        assert set(np.unique(z["status"])) <= {0, 2} and np.isfinite(z["slope"][z["status"] == 0]).all()
    assert (out / "maps.png").read_bytes()[:4] == b"\x89PNG"
    assert "| slope |" in (out / "report.md").read_text()
    (out / "mine.txt").write_text("keep")
    assert cli.main(argv) == 0                  # a previous output is replaced, a file of the user's kept
    assert (out / "mine.txt").read_text() == "keep" and (out / "maps.npz").is_file()
    other = tmp_path / "other"
    other.mkdir()
    (other / "mine.txt").write_text("keep")
    assert cli.main([*argv[:argv.index("--out") + 1], str(other), *argv[argv.index("--out") + 2:]]) == 2
    assert "--overwrite" in capsys.readouterr().err and sorted(p.name for p in other.iterdir()) == ["mine.txt"]


def test_fix_holds_a_parameter_besides_the_study_values_and_bound_frees_one(tmp_path, capsys):
    cap, _ = sphere_capture(size=6, lights=12, noise=0.01)
    folder = write_light_capture(tmp_path / "cap", cap.frames, cap.lights, cap.mask, cap.normals)
    base = ["fit-maps", "--data", str(folder), "--quiet"]
    assert cli.main(base + ["--out", str(tmp_path / "a"), "--fix", "absorption=0"]) == 0, capsys.readouterr().err
    with np.load(tmp_path / "a" / "maps.npz") as z:
        assert {"slope", "beta"} <= set(z.files) and not {"absorption", "n"} & set(z.files)    # n still held
    assert cli.main(base + ["--out", str(tmp_path / "b"), "--bound", "n=1.3,1.5"]) == 0, capsys.readouterr().err
    with np.load(tmp_path / "b" / "maps.npz") as z:
        assert {"slope", "beta", "absorption", "n"} <= set(z.files)


def test_an_interrupted_fit_exits_130_and_leaves_the_previous_output(tmp_path, monkeypatch, capsys):
    import torchskin.maps.fit as map_fit

    cap, _ = sphere_capture(size=6, lights=12, noise=0.01)
    folder = write_light_capture(tmp_path / "cap", cap.frames, cap.lights, cap.mask, cap.normals)
    out = tmp_path / "maps"
    argv = ["fit-maps", "--data", str(folder), "--out", str(out), "--quiet", "--chunk", "5"]
    assert cli.main(argv) == 0
    before = (out / "maps.npz").read_bytes()
    calls = []
    real_fit = map_fit.fit

    def interrupted(*args, **kwargs):
        calls.append(1)
        if len(calls) == 2:                                    # the second chunk
            raise KeyboardInterrupt
        return real_fit(*args, **kwargs)

    monkeypatch.setattr(map_fit, "fit", interrupted)
    capsys.readouterr()
    assert cli.main(argv) == 130
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "interrupted (SIGINT)" in err
    assert (out / "maps.npz").read_bytes() == before and sorted(p.name for p in tmp_path.iterdir()) == ["cap", "maps"]
