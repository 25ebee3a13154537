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


def yale_face(root):
    """The Yale B02 face of folder ``root`` at half resolution, padded by 20 px: photometric-stereo normals
    (zero outside the face), the face mask and a pigment albedo from the shading-free gray, each (1, ·, H, W)."""
    from torchskin.capture import photometric_stereo
    from torchskin.capture.skin_color import pigment_albedo
    from torchskin.data.photometric import load_yale

    ys = load_yale(root, torch.float64)
    n, gray, valid = photometric_stereo(ys.images[None], ys.lights, shadow=0.05, highlight=0.99)
    n, gray, valid = (F.avg_pool2d(t.double(), 2) for t in (n, gray, valid))
    n = n / n.norm(dim=1, keepdim=True).clamp_min(1e-12)
    n, gray, valid = (F.pad(t, (20,) * 4) for t in (n, gray, valid))
    mask = (valid > 0.99) & (n[:, 2:3] > 0.2)
    density = -torch.log((gray / gray[mask].quantile(0.9)).clamp(0.05, 1.0))
    return n * mask, mask, pigment_albedo(density) * mask
