"""torchskin.align operations: warp, invariants, colour transform, checker, metrics."""
import pytest
import torch

from torchskin.align import Warp, flow_valid_mask, warp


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
