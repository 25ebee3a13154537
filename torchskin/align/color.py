"""Affine color transform between two light sources from color-checker patches (eqs 4.9–4.13)."""
from __future__ import annotations

import torch
from torch import Tensor, nn

from torchskin._checks import as_tensor, check_finite, check_shape
from torchskin.errors import InputError
from torchskin.geometry.warp import check_image

# relative singular value under which the patch colors count as degenerate (rank < 4 with the offset)
DEGENERATE_RTOL = 1e-6


class DegenerateColorsError(InputError):
    """Patch colors that do not determine an affine color transform (all on a plane, a line or one
    point of RGB space)."""


def color_design_matrix(src: Tensor) -> Tensor:
    """Eq 4.10: the ``(3N, 12)`` matrix F stacking, per patch ``(r, g, b)``, the rows
    ``[A_i B_i C_i Id]`` so that ``F v = L`` with ``v = (T_11, T_12, …, T_33, c_1, c_2, c_3)``.

    Example:
        >>> color_design_matrix(torch.tensor([[0.1, 0.2, 0.3]]))[1]
        tensor([0.0000, 0.0000, 0.0000, 0.1000, 0.2000, 0.3000, 0.0000, 0.0000, 0.0000, 0.0000, 1.0000,
                0.0000])
    """
    N = src.shape[0]
    eye = torch.eye(3, dtype=src.dtype, device=src.device)
    blocks = torch.einsum("ij,nk->nijk", eye, src).reshape(N, 3, 9)      # A_i, B_i, C_i side by side
    return torch.cat([blocks, eye.expand(N, 3, 3)], -1).reshape(3 * N, 12)


def fit_color_transform(src: Tensor, dst: Tensor) -> tuple[Tensor, Tensor]:
    """Least-squares affine map ``dst ≈ T src + c`` (eqs 4.9–4.13).

    Solves ``F v = L`` (eq 4.12; 72 × 12 for a 24-patch checker) with ``torch.linalg.lstsq``,
    so it is differentiable in both patch sets.

    Args:
        src: ``(N, 3)`` patch colors under the source light (the flash), ``N >= 4``.
        dst: ``(N, 3)`` the same patches under the target light (the LEDs).

    Returns:
        ``T (3, 3)`` and ``c (3,)``.

    Raises:
        ValueError: fewer than 4 patches, mismatched shapes or NaN.
        DegenerateColorsError: patch colors that do not determine an affine map (all on a plane,
            a line or one point of RGB space); a ``ValueError``.

    Example:
        >>> src = torch.rand(24, 3, generator=torch.Generator().manual_seed(0))
        >>> T0, c0 = torch.tensor([[0.9, 0.1, 0.0], [0.05, 1.1, 0.0], [0.0, 0.1, 0.8]]), torch.tensor([0.01, 0.0, 0.02])
        >>> T, c = fit_color_transform(src, src @ T0.T + c0)
        >>> torch.allclose(T, T0, atol=1e-5) and torch.allclose(c, c0, atol=1e-5)
        True
    """
    src = check_finite(check_shape(as_tensor(src, "src"), "src", ndim=2, last=(3,)), "src")
    dst = check_finite(check_shape(as_tensor(dst, "dst", like=src), "dst", ndim=2, last=(3,)), "dst")
    if dst.shape != src.shape:
        raise ValueError(f"dst: expected the same patches as src {tuple(src.shape)}, got {tuple(dst.shape)}")
    if src.shape[0] < 4:
        raise ValueError(f"src: an affine color transform needs at least 4 patches, got {src.shape[0]}")
    augmented = torch.cat([src, torch.ones_like(src[:, :1])], 1)
    sv = torch.linalg.svdvals(augmented.detach())
    if float(sv[-1]) <= DEGENERATE_RTOL * float(sv[0]):
        rank = int((sv > DEGENERATE_RTOL * sv[0]).sum())
        raise DegenerateColorsError(f"src: degenerate patch colors (rank {rank} of 4 with the offset): the patches lie "
                         "on a plane, line or point of RGB space and do not determine T and c; "
                         "use patches of different hues and brightnesses")
    v = torch.linalg.lstsq(color_design_matrix(src), dst.reshape(-1, 1)).solution[:, 0]
    return v[:9].reshape(3, 3), v[9:]


def apply_color_transform(img: Tensor, T: Tensor, c: Tensor) -> Tensor:
    """Eq 4.9 per pixel: ``T I + c``.

    Args:
        img: ``(B, 3, H, W)``.
        T: ``(3, 3)``; c: ``(3,)``.

    Returns:
        ``(B, 3, H, W)``.

    Example:
        >>> img = torch.ones(1, 3, 2, 2)
        >>> apply_color_transform(img, 2 * torch.eye(3), torch.tensor([0.0, 0.5, 1.0]))[0, :, 0, 0]
        tensor([2.0000, 2.5000, 3.0000])
    """
    check_image(img, "img", channels=3)
    T = check_finite(check_shape(as_tensor(T, "T", like=img), "T", ndim=2, last=(3, 3)), "T")
    c = check_finite(check_shape(as_tensor(c, "c", like=img), "c", ndim=1, last=(3,)), "c")
    return torch.einsum("ij,bjhw->bihw", T, img) + c[None, :, None, None]


class ColorTransform(nn.Module):
    """Module form of :func:`apply_color_transform` with ``T`` and ``c`` as buffers;
    :meth:`fit` builds one from patches.

    Example:
        >>> src = torch.rand(6, 3, generator=torch.Generator().manual_seed(1))
        >>> m = ColorTransform.fit(src, 2 * src + 0.1)
        >>> m(src.T.reshape(1, 3, 2, 3)).allclose((2 * src + 0.1).T.reshape(1, 3, 2, 3), atol=1e-5)
        True
    """

    def __init__(self, T: Tensor, c: Tensor):
        super().__init__()
        self.register_buffer("T", as_tensor(T, "T"))
        self.register_buffer("c", as_tensor(c, "c"))

    @classmethod
    def fit(cls, src: Tensor, dst: Tensor) -> "ColorTransform":
        return cls(*fit_color_transform(src, dst))

    def forward(self, img: Tensor) -> Tensor:
        return apply_color_transform(img, self.T, self.c)
