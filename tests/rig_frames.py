"""What the alignment tests render captures with: a pigment texture, the camera's color mixing and its noise."""
import torch
import torch.nn.functional as F

# the camera's color mixing and offset, and its sensor noise
M = torch.tensor([[1.10, 0.06, 0.00], [0.02, 0.95, 0.03], [0.04, 0.00, 0.82]], dtype=torch.float64)
B = torch.tensor([0.01, 0.00, 0.02], dtype=torch.float64)
NOISE = dict(read_noise=0.002, shot_noise=5e-5)


def pigment(H, W, seed=0):
    """A smooth pigment density ``(1, 1, H, W)``, ≥ 0: two octaves of bicubic noise."""
    g = torch.Generator().manual_seed(seed)
    p = torch.zeros(1, 1, H, W, dtype=torch.float64)
    for cells, weight in ((4, 0.6), (12, 0.5)):
        coarse = torch.rand(1, 1, cells, cells, generator=g, dtype=torch.float64)
        p = p + weight * F.interpolate(coarse, size=(H, W), mode="bicubic", align_corners=False)
    return p.clamp_min(0)
