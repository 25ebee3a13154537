"""The light stage's parts: sphere point sets, the Beckmann specular model, synthetic motion."""
import math

import pytest
import torch
from torch.autograd import gradcheck

from torchskin.capture.motion import invert_flow, motion_flow, move_capture
from torchskin.geometry.warp import warp
from torchskin.data.photometric import sphere_normals
from torchskin.capture import Flash, LightStage, Materials, flash_falloff_map, render_capture
from torchskin.capture.sphere_points import fibonacci_sphere, icosphere
from torchskin.capture.skin_color import pigment_albedo
from torchskin.models import BeckmannSpecular, Directions, beckmann_specular_radiance, build_model


def test_sphere_points():
    for s, count in ((0, 12), (1, 42), (2, 162)):
        v = icosphere(s)
        assert v.shape == (count, 3)
        torch.testing.assert_close(v.norm(dim=1), torch.ones(count, dtype=torch.float64))
    p = fibonacci_sphere(2000)
    assert float(p.mean(0).abs().max()) < 1e-3 and float((p[:, 2] > 0).float().mean()) == 0.5
    with pytest.raises(ValueError, match="count"):
        fibonacci_sphere(0)


# ---- the specular lobe as a registered model ------------------------------------------------

def test_beckmann_specular_registered_and_function_equals_module():
    m = build_model("beckmann-specular", albedo=0.2, roughness=0.25, n=1.5, dtype=torch.float64)
    assert isinstance(m, BeckmannSpecular) and m.registry_name == "beckmann-specular"
    ti = torch.tensor([0.1, 0.5, 1.0, 1.4], dtype=torch.float64)
    ts = torch.tensor([0.2, 0.5, 0.3, 1.5], dtype=torch.float64)
    ps = torch.tensor([0.0, 0.3, 2.0, 3.1], dtype=torch.float64)
    torch.testing.assert_close(m(ti, ts, ps), beckmann_specular_radiance(ti, ts, ps, 0.2, 0.25, 1.5))
    assert set(BeckmannSpecular.bounds()) == {"albedo", "roughness", "n"}
    assert all(s.lower < s.default < s.upper for s in BeckmannSpecular.specs)


def test_beckmann_specular_closed_form_and_reciprocity():
    # mirror direction at normal incidence: D = 1/(π m²), F = ((n−1)/(n+1))², L = ρ D F / 4
    L = beckmann_specular_radiance(0.0, 0.0, 0.0, 0.5, 0.3, 1.5)
    assert float(L) == pytest.approx(0.5 * (0.2 ** 2) / (math.pi * 0.09) / 4, rel=1e-6)   # float32
    g = torch.Generator().manual_seed(0)
    ti, ts = (torch.rand(200, generator=g, dtype=torch.float64) * 1.5 for _ in range(2))
    ps = torch.rand(200, generator=g, dtype=torch.float64) * 2 * math.pi
    fwd = beckmann_specular_radiance(ti, ts, ps, 0.3, 0.4, 1.4) / torch.cos(ti)
    back = beckmann_specular_radiance(ts, ti, ps, 0.3, 0.4, 1.4) / torch.cos(ts)
    assert float(((fwd - back).abs() / fwd.abs().clamp_min(1e-300)).max()) < 1e-12
    # brightest in the mirror direction, and finite at grazing angles and below the horizon
    assert float(beckmann_specular_radiance(0.5, 0.5, 0.0, 0.1, 0.3, 1.4)) > \
        float(beckmann_specular_radiance(0.5, 0.5, 1.0, 0.1, 0.3, 1.4))
    edge = beckmann_specular_radiance(torch.tensor([math.pi / 2, 0.0, math.pi / 2]),
                                      torch.tensor([math.pi / 2, math.pi / 2, 0.0]), 0.0, 0.1, 0.3, 1.4)
    assert torch.isfinite(edge).all() and float(edge[0]) == 0.0 and float(edge[2]) == 0.0


@pytest.mark.parametrize("where", ["interior", "lower", "upper", "normal"])
def test_beckmann_specular_gradcheck(where):
    vals = {"interior": (0.3, 0.4, 1.4), "lower": (0.0, 0.02, 1.0), "upper": (1.0, 1.0, 2.5),
            "normal": (0.2, 0.3, 1.38)}[where]
    p = [torch.tensor(v, dtype=torch.float64, requires_grad=True) for v in vals]
    if where == "normal":
        ti = torch.tensor([1e-3, 2e-3], dtype=torch.float64, requires_grad=True)
        ts = torch.tensor([1e-3, 0.01], dtype=torch.float64, requires_grad=True)
    else:
        ti = torch.tensor([0.2, 0.7, 1.3], dtype=torch.float64, requires_grad=True)
        ts = torch.tensor([0.4, 0.7, 1.5], dtype=torch.float64, requires_grad=True)
    ps = torch.full_like(ti, 0.3).requires_grad_()
    assert gradcheck(beckmann_specular_radiance, (ti, ts, ps, *p))


def test_beckmann_model_parameters_get_gradients():
    m = BeckmannSpecular(dtype=torch.float64)
    d = Directions.from_angles(torch.tensor([0.3]), torch.tensor([0.4]), torch.tensor([0.1]))
    L = m.evaluate(m.physical(), d)
    L.sum().backward()
    assert all(torch.isfinite(p.grad).all() and float(p.grad.abs()) > 0 for p in m.parameters())


# ---- synthetic motion: ground truth in the warp convention ----------------------------------

def _smooth_image(H=48, W=48):
    ys, xs = torch.meshgrid(torch.arange(H, dtype=torch.float64), torch.arange(W, dtype=torch.float64),
                            indexing="ij")
    return torch.stack([torch.sin(xs / 5) + 2, torch.cos(ys / 7) + 2, torch.sin((xs + ys) / 9) + 2])[None]


@pytest.mark.parametrize("kind", ["rigid", "nonrigid"])
def test_motion_flow_magnitude_and_inverse(kind):
    f = motion_flow(kind, 4.0, 2, 40, 48, torch.Generator().manual_seed(3))
    torch.testing.assert_close(f.norm(dim=1).flatten(1).amax(1), torch.full((2,), 4.0, dtype=torch.float64))
    g = invert_flow(f)
    # g undoes f: warp(warp(img, g), f) = img up to interpolation
    torch.testing.assert_close(warp(f, g) + g, torch.zeros_like(g), atol=1e-5, rtol=0)


def test_move_capture_flow_is_the_warp_convention():
    n, mask = sphere_normals(48, dtype=torch.float64)
    n, mask = n[None], mask[None, None]
    still = render_capture(LightStage.ideal(), n, _smooth_image() * 0.2, None, materials=Materials(specular=None))
    for kind in ("rigid", "nonrigid"):
        moved = move_capture(still, kind, magnitude=3.0, seed=2)
        assert float(moved.flow["C"].abs().max()) == 0 and torch.equal(moved.images["C"], still.images["C"])
        for name in ("X", "flash_cross"):
            back = warp(moved.images[name], moved.flow[name])
            inner = (mask & (n[:, 2:3] > 0.5)).expand_as(back)       # away from the silhouette
            undone = float((back - still.images[name])[inner].abs().mean())
            assert undone < 0.2 * float((moved.images[name] - still.images[name])[inner].abs().mean())
    # a fixed clockwise rotation of one frame, and fresh noise after the motion
    rot = move_capture(still, "rigid", angle=10.0, frames=["Xc"], read_noise=0.01, seed=1)
    assert set(k for k, v in rot.flow.items() if v.abs().max() > 0) == {"Xc"}
    assert float(rot.flow["Xc"][0, 1, 24, 47]) > 0                   # the right edge moves down
    assert float((rot.images["X"] - still.images["X"]).std()) == pytest.approx(0.01, rel=0.05)
    assert still.flow["Xc"].abs().max() == 0                         # the input is not modified
    with pytest.raises(ValueError, match="kind"):
        move_capture(still, "wobbly")
    with pytest.raises(KeyError, match="frames"):
        move_capture(still, frames=["W"])
    with pytest.raises(ValueError, match="magnitude"):
        move_capture(still, magnitude=(5.0, 2.0))


def test_flash_falloff_stays_in_the_camera_frame_when_the_subject_moves():
    """The flash sits on the camera: a moved flash frame is M (moved subject · rest fall-off) + b."""
    n, mask = sphere_normals(48, dtype=torch.float64)
    n, mask = n[None], mask[None, None]
    albedo = torch.stack([_smooth_image()[0, 0] * 0.2 + 0.3] * 3)[None]
    M = torch.tensor([[1.1, 0.05, 0.0], [0.0, 0.9, 0.1], [0.05, 0.0, 0.8]], dtype=torch.float64)
    b = torch.tensor([0.01, 0.0, 0.02], dtype=torch.float64)
    flat = render_capture(LightStage.ideal(), n, albedo, mask, materials=Materials(specular=None),
                          flash=Flash(transform=(M, b)))
    lit = render_capture(LightStage.ideal(), n, albedo, mask, materials=Materials(specular=None),
                         flash=Flash(transform=(M, b), falloff=0.8))
    moved_flat = move_capture(flat, "rigid", magnitude=6.0, seed=3)
    moved_lit = move_capture(lit, "rigid", magnitude=6.0, seed=3)
    fall = flash_falloff_map(48, 48, 0.8)
    inner = warp((mask & (n[:, 2:3] > 0.5)).double(), invert_flow(moved_lit.flow["flash_cross"])) > 0.999
    ratio = (moved_lit.images["flash_cross"] - b[:, None, None]) / (moved_flat.images["flash_cross"] - b[:, None, None])
    torch.testing.assert_close(ratio[inner.expand_as(ratio)], fall.expand_as(ratio)[inner.expand_as(ratio)],
                               rtol=1e-9, atol=0)
    # the LED frames carry no fall-off
    torch.testing.assert_close(moved_lit.images["X"], moved_flat.images["X"], rtol=0, atol=0)


def test_flash_exposure_scales_the_flash_frames_only():
    n, mask = sphere_normals(16, dtype=torch.float64)
    n, mask = n[None], mask[None, None]
    albedo = torch.full((1, 3, 16, 16), 0.4, dtype=torch.float64) * mask
    one = render_capture(LightStage.dome(), n, albedo, mask, flash=Flash(falloff=0.3)).images
    pi = render_capture(LightStage.dome(), n, albedo, mask, flash=Flash(falloff=0.3, exposure=math.pi)).images
    for name in one:
        factor = math.pi if name.startswith("flash") else 1.0
        torch.testing.assert_close(pi[name], factor * one[name], rtol=1e-14, atol=0)
    # exposed like C (C = ρ under the full sphere): a pixel facing the near-axial flash reads about ρ
    assert float(pi["flash_cross"][0, :, 8, 8].mean()) == pytest.approx(0.4, rel=0.01)
    import numpy as np

    for good in (np.float32(math.pi), torch.tensor(math.pi), 3):
        assert torch.allclose(render_capture(LightStage.dome(), n, albedo, mask,
                                             flash=Flash(falloff=0.3, exposure=good)).images["flash_cross"],
                              float(good) * one["flash_cross"], rtol=1e-6, atol=0)
    for bad in (0.0, -1.0, math.nan, math.inf, "2", True, None):
        with pytest.raises(ValueError, match="flash_exposure: expected a finite number > 0"):
            render_capture(LightStage.dome(), n, albedo, mask, flash=Flash(exposure=bad))


def test_chart_stays_still_and_pigment_albedo():
    n, mask = sphere_normals(64, dtype=torch.float64)
    n, mask = n[None], mask[None, None]
    small = mask & ((n[:, :1] ** 2 + n[:, 1:2] ** 2) < 0.16)
    alb = pigment_albedo(torch.rand(1, 1, 64, 64, generator=torch.Generator().manual_seed(0),
                                    dtype=torch.float64)) * small
    cap = render_capture(LightStage.ideal(), n, alb, small, checker="bottom-right")
    moved = move_capture(cap, "rigid", magnitude=4.0)
    chart = cap.truth["checker"] != -1
    assert torch.equal(moved.images["X"][..., chart], cap.images["X"][..., chart])
    with pytest.raises(ValueError, match="pigment"):
        pigment_albedo(-torch.ones(1, 1, 2, 2))


# ---- render_capture through the models' indexed evaluation ---------------------------------

def _region_scene(size=12):
    n, mask = sphere_normals(size, dtype=torch.float64)
    n, mask = torch.stack([n, n.flip(-1)]), torch.stack([mask, mask.flip(-1)])[:, None]
    alb = torch.rand(2, 3, size, size, generator=torch.Generator().manual_seed(0), dtype=torch.float64) * mask
    regions = (torch.arange(size)[None, :, None] * 3 // size).expand(2, size, size).contiguous()  # 0, 1, 2
    model = build_model("absorptive-gaussian", batch_shape=(4,), dtype=torch.float64)  # region 3 unused
    model.set(slope=torch.tensor([0.2, 0.4, 0.6, 0.8], dtype=torch.float64),
              absorption=torch.tensor([0.1, 0.3, 0.5, 0.2], dtype=torch.float64),
              beta=torch.tensor([0.3, 0.5, 0.7, 0.4], dtype=torch.float64))
    return n, mask, alb, regions, model


def test_render_capture_per_region_per_pixel_and_global_agree():
    n, mask, alb, regions, model = _region_scene()
    stage = LightStage.dome()
    by_region = render_capture(stage, n, alb, mask, materials=Materials(model=model, regions=regions),
                               flash=Flash(falloff=0.2))
    graph = render_capture(stage, n, alb, mask, materials=Materials(model=model, regions=regions),
                           flash=Flash(falloff=0.2), differentiable=True)
    # the same parameters per pixel (batch shape (B, H, W)) and, for one region, globally
    per_pixel = build_model("absorptive-gaussian", batch_shape=(2, 12, 12), dtype=torch.float64)
    per_pixel.set(**{k: v.detach()[regions] for k, v in model.physical().items() if k != "sub_slope"})
    pixels = render_capture(stage, n, alb, mask, materials=Materials(model=per_pixel), flash=Flash(falloff=0.2))
    one = build_model("absorptive-gaussian", dtype=torch.float64)
    one.set(**{k: v.detach()[1] for k, v in model.physical().items() if k != "sub_slope"})
    single = render_capture(stage, n, alb, mask, materials=Materials(model=one, regions=None), flash=Flash(falloff=0.2))
    in_one = (regions == 1)[:, None].expand_as(alb) & mask.expand_as(alb)
    for name in by_region.images:
        assert not by_region.images[name].requires_grad and graph.images[name].requires_grad
        assert torch.equal(graph.images[name].detach(), by_region.images[name])
        assert torch.equal(pixels.images[name], by_region.images[name])
        torch.testing.assert_close(single.images[name][in_one], by_region.images[name][in_one], rtol=0, atol=1e-12)
        assert float(by_region.images[name].abs().max()) > 0
    with pytest.raises(ValueError, match="regions"):
        render_capture(stage, n, alb, mask, materials=Materials(model=model, regions=regions + 2))
    with pytest.raises(ValueError, match="regions"):
        render_capture(stage, n, alb, mask, materials=Materials(model=model, regions=regions[:1]))
    with pytest.raises(ValueError, match="batch_shape"):
        render_capture(stage, n, alb, mask, materials=Materials(model=build_model("lambertian", batch_shape=(3, 2))))


def test_render_capture_differentiable_in_the_model_parameters():
    n, mask, alb, regions, model = _region_scene()
    stage = LightStage.dome(count=12, subdivisions=1)
    cap = render_capture(stage, n, alb, mask, materials=Materials(model=model, regions=regions), differentiable=True)
    sum(img.sum() for img in cap.images.values()).backward()
    for name, raw in model.named_parameters():
        assert raw.grad is not None and torch.isfinite(raw.grad).all(), name
        assert bool((raw.grad[:3].abs() > 1e-8).all()), (name, raw.grad)     # regions present
        assert float(raw.grad[3]) == 0.0, name                                 # region absent
    # the gradient is the right one: a central difference on one raw parameter
    raw = model.raw_slope
    analytic = float(raw.grad[1])
    h = 1e-6
    with torch.no_grad():
        values = []
        for step in (h, -h):
            raw[1] += step
            c = render_capture(stage, n, alb, mask, materials=Materials(model=model, regions=regions))
            values.append(float(sum(img.sum() for img in c.images.values())))
            raw[1] -= step
    assert analytic == pytest.approx((values[0] - values[1]) / (2 * h), rel=1e-5)
    # per pixel (B, H, W) and global () models, and a specular model passed in, get gradients too
    per_pixel = build_model("lambertian", batch_shape=(2, 12, 12), albedo=0.5, dtype=torch.float64)
    shiny = build_model("beckmann-specular", dtype=torch.float64)
    cap = render_capture(stage, n, alb, mask, materials=Materials(model=per_pixel, specular=shiny), differentiable=True)
    cap.images["flash_co"].sum().backward()
    g = per_pixel.raw_albedo.grad
    assert bool((g[mask[:, 0]] != 0).all()) and float(g[~mask[:, 0]].abs().max()) == 0.0
    assert all(p.grad is not None and float(p.grad.abs()) > 0 for p in shiny.parameters())
    # off by default: no graph to the parameters
    plain = build_model("lambertian", albedo=0.5, dtype=torch.float64)
    assert not render_capture(stage, n, alb, mask, materials=Materials(model=plain)).images["X"].requires_grad


def test_shading_chunks_checkpointed_give_the_same_values_and_gradients():
    from torchskin.capture.shading import pixel_parameters, pixel_shading

    n, mask, _, regions, model = _region_scene(8)
    normals = n.permute(0, 2, 3, 1)[mask[:, 0]]
    leds = LightStage.dome(count=12, subdivisions=1).led_directions
    view = torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64)
    results = []
    for chunk in (1 << 22, 7 * 12):                     # one chunk; chunks of 7 pixels
        model.zero_grad()
        L = pixel_shading(model, pixel_parameters(model, regions, mask), normals, leds, view, chunk=chunk)
        L.sum().backward()
        results.append((L.detach(), [p.grad.clone() for p in model.parameters()]))
    assert results[0][0].shape == (normals.shape[0], 12) and float(results[0][0].max()) > 0
    # equal up to rounding: the vectorized maths rounds by chunk length
    torch.testing.assert_close(results[0][0], results[1][0], rtol=1e-12, atol=1e-14)
    for a, b in zip(results[0][1], results[1][1]):
        torch.testing.assert_close(a, b, rtol=1e-12, atol=1e-14)


# ---- a batched, device-movable stage and capture ---------------------------------------------

def _tilted_dome(angle_deg=10.0, **kwargs):
    """The dome's LEDs rotated about the y axis: a second stage of the same layout."""
    a = math.radians(angle_deg)
    R = torch.tensor([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]], dtype=torch.float64)
    dome = LightStage.dome(**kwargs)
    return LightStage(dome.led_directions @ R.T, dome.solid_angle, **kwargs)


def test_per_item_stage_renders_each_item_as_alone():
    n, mask = sphere_normals(20, dtype=torch.float64)
    n, mask = n[None].expand(2, -1, -1, -1), mask[None, None].expand(2, -1, -1, -1)
    albedo = torch.full((2, 3, 20, 20), 0.5, dtype=torch.float64) * mask
    stages = [LightStage.dome(flash_falloff=0.1), _tilted_dome(flash_offset=(0.0, 0.1), flash_falloff=0.4)]
    both = LightStage.stack(stages)
    assert both.batch_shape == (2,) and both.led_directions.shape == (2, 40, 3)
    cap = render_capture(both, n, albedo, mask, checker=None)
    for i, stage in enumerate(stages):
        alone = render_capture(stage, n[i:i + 1], albedo[i:i + 1], mask[i:i + 1])
        item = cap[i]
        for name, img in alone.images.items():
            torch.testing.assert_close(item.images[name], img, rtol=1e-12, atol=1e-14)
        torch.testing.assert_close(item.truth["flash_direction"], stage.flash_direction[None])
    worst = max(float((cap.images[k][0] - cap.images[k][1]).abs().max()) for k in ("X", "flash_cross"))
    print(f"largest difference between the two stages' frames: {worst:.3g}")
    assert worst > 1e-3                                                # the stages do differ
    with pytest.raises(ValueError, match="batch_shape"):
        render_capture(LightStage.stack(stages * 2), n, albedo, mask)


def test_stage_and_capture_move_between_dtypes_and_index():
    stage = LightStage.stack([LightStage.dome(), LightStage.dome(flash_falloff=0.2)]).to(dtype=torch.float32)
    assert stage.led_directions.dtype == torch.float32 and stage.flash_direction.dtype == torch.float32
    assert stage[0].batch_shape == () and float(stage[1].flash_falloff) == pytest.approx(0.2)
    torch.testing.assert_close(stage.falloff_map(5, 5)[1], flash_falloff_map(5, 5, 0.2)[0])
    n, mask = sphere_normals(12)
    cap = render_capture(stage, n[None].expand(2, -1, -1, -1).float(), torch.full((2, 3, 12, 12), 0.5), None)
    assert cap.images["X"].dtype == torch.float32
    wide = cap.to(dtype=torch.float64)
    assert wide.images["flash_co"].dtype == torch.float64 and wide.truth["led_directions"].dtype == torch.float64
    assert wide.mask.dtype == torch.bool and wide[1:].batch_size == 1 and wide[[1, 0]].batch_size == 2
    with pytest.raises(ValueError, match="flash_falloff"):
        LightStage.dome(flash_falloff=-1.0)
    with pytest.raises(ValueError, match="disagree"):
        LightStage(torch.zeros(2, 4, 3), 1.0, flash_falloff=torch.zeros(3))


def test_render_options_are_checked_when_made_and_at_the_door():
    import dataclasses

    from torchskin.capture import SensorNoise

    n, mask = sphere_normals(8, dtype=torch.float64)
    n, mask = n[None], mask[None, None]
    albedo = torch.full((1, 3, 8, 8), 0.4, dtype=torch.float64) * mask
    plain = render_capture(LightStage.dome(), n, albedo, mask).images
    spelled = render_capture(LightStage.dome(), n, albedo, mask, materials=Materials(specular="beckmann-specular"),
                             flash=Flash(exposure=1.0), noise=SensorNoise(read=0.0, shot=0.0, seed=0)).images
    assert all(torch.equal(plain[k], spelled[k]) for k in plain)
    noisy = render_capture(LightStage.dome(), n, albedo, mask, noise=SensorNoise(read=0.01, seed=3))
    assert noisy.truth["read_noise"] == 0.01 and noisy.truth["seed"] == 3
    assert not torch.equal(noisy.images["C"], plain["C"])
    with pytest.raises(ValueError, match="read_noise, shot_noise: expected ≥ 0, got 0.0, -1"):
        SensorNoise(shot=-1)
    with pytest.raises(TypeError, match="materials: expected a Materials, got dict"):
        render_capture(LightStage.dome(), n, albedo, mask, materials={"specular": None})
    with pytest.raises(TypeError, match="noise: expected a SensorNoise, got float"):
        render_capture(LightStage.dome(), n, albedo, mask, noise=0.01)
    with pytest.raises(TypeError):
        render_capture(LightStage.dome(), n, albedo, mask, Materials())          # the options are keyword-only
    with pytest.raises(dataclasses.FrozenInstanceError):
        Flash().exposure = 2.0
