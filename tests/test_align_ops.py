"""torchskin.align operations: warp, invariants, color transform, checker, metrics."""
import math

import pytest
import torch

from torchskin.align import (SUV, AlignmentErrorMetric, ColorTransform, EndpointErrorMetric, IlluminationInvariant,
                             ColorCheckerNotFoundError, SpecularInvariant, Warp, alignment_error, apply_color_transform,
                             endpoint_error, find_color_checker, fit_color_transform, flow_valid_mask,
                             illumination_invariant, specular_invariant, suv, suv_rotation, warp)


def _smooth_image(H=32, W=40, dtype=torch.float64):
    ys, xs = torch.meshgrid(torch.arange(H, dtype=dtype), torch.arange(W, dtype=dtype), indexing="ij")
    return torch.stack([torch.sin(xs / 5) + torch.cos(ys / 7), xs * 0.1 + ys * 0.05], 0)[None]


def test_warp_known_shift_convention():
    img = _smooth_image()
    flow = torch.zeros(1, 2, 32, 40, dtype=torch.float64)
    flow[:, 0], flow[:, 1] = 2.0, -1.0
    out = warp(img, flow)
    # out(x, y) = img(x + 2, y - 1) inside the image
    assert torch.allclose(out[..., 1:, :-2], img[..., :-1, 2:], atol=1e-12)


def test_warp_subpixel_is_linear_interpolation():
    img = _smooth_image()
    flow = torch.zeros(1, 2, 32, 40, dtype=torch.float64)
    flow[:, 0] = 0.25
    out = warp(img, flow)
    expect = 0.75 * img[..., :-1] + 0.25 * img[..., 1:]
    assert torch.allclose(out[..., :-1], expect, atol=1e-12)


def test_warp_flow_leaving_image_border_padding_and_mask():
    img = _smooth_image()
    flow = torch.zeros(1, 2, 32, 40, dtype=torch.float64)
    flow[:, 0] = 100.0
    out = warp(img, flow)
    assert torch.allclose(out, img[..., -1:].expand_as(img))           # border: last column
    assert torch.count_nonzero(warp(img, flow, padding="zeros")) == 0
    assert not flow_valid_mask(flow).any()
    assert flow_valid_mask(torch.zeros_like(flow)).all()


def test_warp_gradcheck():
    img = torch.rand(1, 2, 6, 7, dtype=torch.float64, requires_grad=True)
    flow = (0.3 + 0.4 * torch.rand(1, 2, 6, 7, dtype=torch.float64)).requires_grad_()
    assert torch.autograd.gradcheck(lambda i, f: warp(i, f), (img, flow))


def test_warp_module_equals_function_and_no_in_place():
    img, flow = torch.rand(2, 3, 9, 9), torch.randn(2, 2, 9, 9)
    img0, flow0 = img.clone(), flow.clone()
    assert torch.equal(Warp(padding="zeros")(img, flow), warp(img, flow, padding="zeros"))
    assert torch.equal(img, img0) and torch.equal(flow, flow0)


@pytest.mark.parametrize("img, flow, match", [
    (torch.rand(1, 3, 8, 8), torch.zeros(1, 2, 8, 9), "flow: expected shape"),
    (torch.rand(1, 3, 8, 8), torch.zeros(1, 3, 8, 8), "flow: expected 2 channels"),
    (torch.rand(3, 8, 8), torch.zeros(1, 2, 8, 8), "img: expected shape"),
    (torch.full((1, 1, 4, 4), float("nan")), torch.zeros(1, 2, 4, 4), "img: expected finite"),
    (torch.rand(1, 1, 4, 4), torch.full((1, 2, 4, 4), float("inf")), "flow: expected finite"),
    (torch.rand(1, 1, 4, 4), torch.zeros(1, 2, 4, 4, dtype=torch.float64), "flow: expected dtype"),
])
def test_warp_bad_input(img, flow, match):
    with pytest.raises(ValueError, match=match):
        warp(img, flow)
    with pytest.raises(ValueError, match="padding"):
        warp(torch.rand(1, 1, 4, 4), torch.zeros(1, 2, 4, 4), padding="wrap")


# ---------------------------------------------------------------- invariants (eq 4.7, eqs 4.14-4.16)
def _pixels(*rgb, dtype=torch.float64):
    return torch.tensor(rgb, dtype=dtype).T.reshape(1, 3, 1, len(rgb))


def test_illumination_invariant_known_colors():
    # pure red: hue 0, rgb/|rgb| = (1, 0, 0); green: hue 1/3; blue: hue 2/3; gray: hue 0
    out = illumination_invariant(_pixels([1, 0, 0], [0, 0.5, 0], [0, 0, 2], [0.3, 0.3, 0.3]))
    expect = 0.5 * torch.tensor([[0 + 1, 0, 0], [1 / 3, 1 / 3 + 1, 1 / 3], [2 / 3, 2 / 3, 2 / 3 + 1],
                                 [1 / math.sqrt(3)] * 3], dtype=torch.float64)
    assert torch.allclose(out[0, :, 0].T, expect, atol=1e-6)


def test_illumination_invariant_scale_invariant_and_black_is_zero():
    img = torch.rand(2, 3, 8, 8, dtype=torch.float64) + 0.05
    assert torch.allclose(illumination_invariant(3.7 * img), illumination_invariant(img), atol=1e-12)
    assert torch.count_nonzero(illumination_invariant(torch.zeros(1, 3, 4, 4))) == 0


def test_illumination_invariant_refuses_gray_images_naming_why():
    with pytest.raises(ValueError, match="needs RGB images .* got 1 channel"):
        illumination_invariant(torch.rand(1, 1, 8, 8))
    with pytest.raises(ValueError, match="expected finite"):
        illumination_invariant(torch.full((1, 3, 2, 2), float("nan")))


def test_illumination_invariant_gradcheck():
    # saturated colors away from the red hue wrap and from gray
    base = torch.tensor([0.2, 0.7, 0.4], dtype=torch.float64).view(1, 3, 1, 1)
    img = (base + 0.05 * torch.rand(1, 3, 4, 4, dtype=torch.float64)).requires_grad_()
    assert torch.autograd.gradcheck(illumination_invariant, (img,))


def test_suv_rotation_is_a_rotation_taking_s_to_z():
    for s in ([1.0, 1.0, 1.0], [0.9, 0.5, 0.2], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]):
        s = torch.tensor(s, dtype=torch.float64)
        R = suv_rotation(s)
        assert torch.allclose(R @ R.T, torch.eye(3, dtype=torch.float64), atol=1e-12)
        assert abs(float(torch.linalg.det(R)) - 1) < 1e-12
        assert torch.allclose(R @ (s / s.norm()), torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64), atol=1e-12)


def test_specular_invariant_of_source_color_is_zero_and_removes_highlights():
    s = torch.tensor([1.0, 0.85, 0.7], dtype=torch.float64)
    pure = 4.0 * s.view(1, 3, 1, 1).expand(1, 3, 3, 3)
    assert specular_invariant(pure, s).abs().max() < 1e-12
    diffuse = torch.rand(2, 3, 5, 5, dtype=torch.float64)
    highlight = torch.rand(2, 1, 5, 5, dtype=torch.float64) * s.view(1, 3, 1, 1)
    assert torch.allclose(specular_invariant(diffuse + highlight, s), specular_invariant(diffuse, s), atol=1e-12)
    assert specular_invariant(diffuse, s).shape == (2, 2, 5, 5)
    # per-batch source colors
    two = torch.stack([s, torch.tensor([1.0, 1.0, 1.0], dtype=torch.float64)])
    assert suv(diffuse, two).shape == (2, 3, 5, 5)


def test_suv_gradcheck_in_image_and_source_color():
    img = torch.rand(1, 3, 3, 3, dtype=torch.float64, requires_grad=True)
    s = torch.tensor([0.9, 0.6, 0.3], dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(suv, (img, s))


def test_suv_bad_input():
    with pytest.raises(ValueError, match="needs RGB images"):
        suv(torch.rand(1, 2, 4, 4), torch.ones(3))
    with pytest.raises(ValueError, match="non-zero color"):
        suv(torch.rand(1, 3, 4, 4), torch.zeros(3))
    with pytest.raises(ValueError, match="non-negative"):
        suv(torch.rand(1, 3, 4, 4), torch.tensor([1.0, -0.2, 0.3]))
    with pytest.raises(ValueError, match=r"source_color: expected \(3,\) or \(B=1"):
        suv(torch.rand(1, 3, 4, 4), torch.ones(2, 3))


def test_invariant_modules_equal_functions_and_inputs_untouched():
    img = torch.rand(2, 3, 6, 6)
    keep = img.clone()
    s = torch.tensor([1.0, 0.9, 0.8])
    assert torch.equal(IlluminationInvariant()(img), illumination_invariant(img))
    assert torch.equal(SUV(s)(img), suv(img, s))
    assert torch.equal(SpecularInvariant(s)(img), specular_invariant(img, s))
    assert torch.equal(img, keep)


# ---------------------------------------------------------------- color transform (eqs 4.9-4.13)

def _transform():
    T = torch.tensor([[0.92, 0.08, -0.03], [0.04, 1.05, 0.02], [-0.02, 0.11, 0.83]], dtype=torch.float64)
    return T, torch.tensor([0.012, -0.004, 0.02], dtype=torch.float64)


@pytest.mark.parametrize("n", [24, 4, 9])
def test_color_transform_recovered_exactly_from_noiseless_patches(n):
    T0, c0 = _transform()
    src = torch.rand(n, 3, dtype=torch.float64, generator=torch.Generator().manual_seed(n))
    T, c = fit_color_transform(src, src @ T0.T + c0)
    assert torch.allclose(T, T0, atol=1e-10) and torch.allclose(c, c0, atol=1e-10)


def test_color_design_matrix_is_72_by_12_for_24_patches():
    from torchskin.align.color import color_design_matrix
    F_ = color_design_matrix(torch.rand(24, 3))
    assert F_.shape == (72, 12)
    assert torch.equal(F_[2, 6:9], F_[0, 0:3]) and torch.equal(F_[:, 9:].sum(0), torch.full((3,), 24.0))


def test_color_transform_refuses_degenerate_patches():
    gray = torch.linspace(0.1, 0.9, 24, dtype=torch.float64)[:, None].expand(24, 3)
    with pytest.raises(ValueError, match="degenerate patch colors"):
        fit_color_transform(gray, gray)
    plane = torch.rand(24, 2, dtype=torch.float64)
    plane = torch.cat([plane, plane.sum(1, keepdim=True)], 1)          # b = r + g
    with pytest.raises(ValueError, match="rank 3 of 4"):
        fit_color_transform(plane, plane)
    with pytest.raises(ValueError, match="at least 4 patches"):
        fit_color_transform(torch.rand(3, 3), torch.rand(3, 3))
    with pytest.raises(ValueError, match="dst: expected the same patches"):
        fit_color_transform(torch.rand(24, 3), torch.rand(23, 3))
    with pytest.raises(ValueError, match="src: expected finite"):
        fit_color_transform(torch.full((24, 3), float("nan")), torch.rand(24, 3))


def test_apply_color_transform_inverts_the_rig_flash_transform():
    T0, c0 = _transform()
    img = torch.rand(2, 3, 5, 5, dtype=torch.float64)
    out = apply_color_transform(img, T0, c0)
    assert torch.allclose(out[1, :, 2, 3], T0 @ img[1, :, 2, 3] + c0)
    back = apply_color_transform(out, torch.linalg.inv(T0), -torch.linalg.inv(T0) @ c0)
    assert torch.allclose(back, img, atol=1e-12)
    assert torch.equal(ColorTransform(T0, c0)(img), out)
    with pytest.raises(ValueError, match="3 channels"):
        apply_color_transform(torch.rand(1, 1, 4, 4), T0, c0)


# ---------------------------------------------------------------- alignment error (eqs 4.17-4.18)

def test_alignment_error_counts_pixels_over_threshold():
    A = torch.ones(1, 3, 4, 5, dtype=torch.float64)
    B = A.clone()
    B[..., 0, :] = 1.2                                   # |1 − 1.2| / 1.2 = 16.7 % ≥ 15 %
    B[..., 1, :] = 1.1                                   # 9.1 % < 15 %
    err = alignment_error(A, B)
    assert torch.allclose(err.e_align, torch.tensor([0.25], dtype=torch.float64))
    assert torch.allclose(err.e_align_std, torch.tensor([math.sqrt(0.25 * 0.75)], dtype=torch.float64))
    ep_row0, ep_row1 = 100 * 0.2 / 1.2, 100 * 0.1 / 1.1
    assert torch.allclose(err.ep_mean, torch.tensor([(ep_row0 + ep_row1) / 4], dtype=torch.float64))
    assert torch.allclose(err.ep[0, 0, 0], torch.full((5,), ep_row0, dtype=torch.float64))
    mask = torch.zeros(1, 1, 4, 5, dtype=torch.bool)
    mask[..., 2:, :] = True
    assert float(alignment_error(A, B, mask).e_align) == 0.0
    assert torch.equal(AlignmentErrorMetric(10.0)(A, B).e_align, alignment_error(A, B, threshold=10.0).e_align)


def test_thesis_tables_report_count_mean_and_sigma():
    # Table 4.9, X1 at 0°: μ = 0.0704, σ = 0.2558 = sqrt(μ (1 − μ))
    assert abs(math.sqrt(0.0704 * (1 - 0.0704)) - 0.2558) < 1e-4


def test_alignment_error_bad_input():
    A = torch.rand(1, 3, 4, 4)
    with pytest.raises(ValueError, match="aligned: expected the reference's shape"):
        alignment_error(A, torch.rand(1, 3, 4, 5))
    with pytest.raises(ValueError, match="mask: empty"):
        alignment_error(A, A, torch.zeros(1, 1, 4, 4, dtype=torch.bool))
    with pytest.raises(ValueError, match="aligned: expected finite"):
        alignment_error(A, torch.full_like(A, float("nan")))
    # a black aligned pixel counts as misaligned unless the reference is black too
    black = torch.zeros(1, 1, 2, 2)
    assert float(alignment_error(torch.ones(1, 1, 2, 2), black).e_align) == 1.0
    assert float(alignment_error(black, black).e_align) == 0.0


def test_endpoint_error_values_and_mask():
    f, t = torch.zeros(2, 2, 4, 4), torch.zeros(2, 2, 4, 4)
    t[0, 0] = 3.0
    t[0, 1] = 4.0
    t[1, 0, 0, 0] = 1.0
    assert torch.allclose(endpoint_error(f, t), torch.tensor([5.0, 1 / 16]))
    m = torch.zeros(1, 1, 4, 4, dtype=torch.bool)
    m[..., 0, 0] = True
    assert torch.allclose(EndpointErrorMetric()(f, t, m), torch.tensor([5.0, 1.0]))
    with pytest.raises(ValueError, match="truth: expected the flow's shape"):
        endpoint_error(f, t[:1])


# ---------------------------------------------------------------- color checker in a photograph

def _photograph(with_chart=True, seed=0):
    """A rendered 24-patch chart, perspective-warped onto a textured background, with noise."""
    import cv2
    import numpy as np

    from torchskin.capture.color_chart import macbeth_reflectance

    refl = macbeth_reflectance(torch.float64).numpy()
    rng = np.random.default_rng(seed)
    H, W = 240, 320
    img = (cv2.resize(rng.random((12, 16, 3)), (W, H), interpolation=cv2.INTER_CUBIC) * 0.3 + 0.1
           + rng.normal(0, 0.03, (H, W, 3))).clip(0, 1)
    if with_chart:
        P, G = 24, 5
        ch, cw = 4 * P + 5 * G, 6 * P + 7 * G
        chart = np.full((ch, cw, 3), 0.02)
        for r in range(4):
            for c in range(6):
                chart[G + r * (P + G):G + r * (P + G) + P, G + c * (P + G):G + c * (P + G) + P] = refl[6 * r + c]
        M = cv2.getPerspectiveTransform(np.float32([[0, 0], [cw, 0], [cw, ch], [0, ch]]),
                                        np.float32([[70, 50], [270, 65], [262, 195], [62, 180]]))
        inside = cv2.warpPerspective(np.ones((ch, cw)), M, (W, H))[..., None]
        img = img * (1 - inside) + cv2.warpPerspective(chart, M, (W, H)) * inside
    img = 0.7 * img + rng.normal(0, 0.005, img.shape)
    return torch.from_numpy(img).permute(2, 0, 1)[None], torch.from_numpy(refl)


def test_find_color_checker_in_a_synthetic_photograph():
    img, refl = _photograph()
    found = find_color_checker(img)
    assert found.means.shape == (24, 3) and found.centers.shape == (24, 2) and found.corners.shape == (4, 2)
    assert (found.means / 0.7 - refl).abs().max() < 0.01             # patch order and values
    # the means feed eq 4.9 directly: the chart under a second light gives back the transform
    T0, c0 = _transform()
    other = apply_color_transform(img, T0, c0)
    T, c = fit_color_transform(found.means, find_color_checker(other).means)
    assert torch.allclose(T, T0, atol=0.02) and torch.allclose(c, c0, atol=0.01)


def test_find_color_checker_says_when_there_is_none():
    img, _ = _photograph(with_chart=False)
    with pytest.raises(ColorCheckerNotFoundError, match="no color checker found"):
        find_color_checker(img)
    with pytest.raises(ValueError, match=r"expected one RGB photograph \(1, 3, H, W\)"):
        find_color_checker(img[:, :1])
    with pytest.raises(ValueError, match="rows, cols"):
        find_color_checker(img, rows=5, cols=5)


def test_every_mask_is_checked_by_one_rule_with_the_callers_error():
    import numpy as np

    from torchskin.align import optical_flow
    from torchskin.align.frames import check_frames
    from torchskin.errors import InputError
    from torchskin.geometry.warp import check_mask

    img = torch.rand(2, 3, 8, 8)
    m = check_mask(torch.tensor([True, False]).repeat(32).reshape(1, 1, 8, 8), img)
    assert m.shape == (2, 1, 8, 8) and m.dtype == torch.bool and int(m.sum()) == 64
    with pytest.raises(ValueError, match=r"mask: expected shape \(2 or 1, 1, 8, 8\), got \(2, 1, 8, 7\)"):
        check_mask(torch.ones(2, 1, 8, 7), img)
    with pytest.raises(ValueError, match=r"region: expected shape \(2 or 1, 1, 8, 8\), got ndarray"):
        check_mask(np.ones((2, 1, 8, 8)), img, "region")
    with pytest.raises(ValueError, match=r"mask: empty for batch item\(s\) \[1\]"):
        check_mask(torch.tensor([1, 0]).reshape(2, 1, 1, 1).expand(2, 1, 8, 8), img, nonempty=True)
    one = torch.rand(1, 3, 8, 8)
    with pytest.raises(ValueError, match=r"mask: expected shape \(1, 1, 8, 8\), got \(3, 1, 8, 8\)"):
        optical_flow(one, one, mask=torch.ones(3, 1, 8, 8))
    with pytest.raises(ValueError, match=r"mask: expected shape \(1, 1, 8, 8\), got \(1, 1, 4, 4\)"):
        endpoint_error(torch.zeros(1, 2, 8, 8), torch.zeros(1, 2, 8, 8), torch.ones(1, 1, 4, 4))
    frames = {n: torch.rand(1, 3, 8, 8) for n in ("X", "Y", "Z", "Xc", "Yc", "Zc", "C")}
    with pytest.raises(InputError, match=r"mask: expected shape \(1, 1, 8, 8\) like C, got \(1, 2, 8, 8\)"):
        check_frames(frames, torch.ones(1, 2, 8, 8), "skip")
