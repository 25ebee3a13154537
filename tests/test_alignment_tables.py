"""The thesis's alignment Tables 4.9/4.10: their published values and the tables' layout and verdict,
and a small reproduction on a rendered sphere."""
import torch
import torch.nn.functional as F

from torchskin.capture.skin_color import pigment_albedo
from torchskin.data.photometric import sphere_normals
from torchskin.studies.thesis.alignment_tables import (ANGLES, BRIGHTNESS, THESIS_BRIGHTNESS, THESIS_ROTATION,
                                                      gradient_tables, markdown_tables)


def test_the_thesis_values_cover_every_column():
    for (sample, axis), row in THESIS_ROTATION.items():
        assert len(row) == len(ANGLES) and len(THESIS_BRIGHTNESS[(sample, axis)]) == len(BRIGHTNESS)
    assert THESIS_ROTATION[("1", "X")][0] == 0.0704 and THESIS_BRIGHTNESS[("2", "Z")][-1] == 0.0486


def _results(worst: float) -> dict:
    """Every column's (μ, σ, μ inner, μ before, μ of the worst shape) with the worst shape at ``worst``."""
    row = {("rot", a): (0.01, 0.02, 0.005, 0.3, worst) for a in ANGLES}
    row.update({("bright", b): (0.01, 0.02, 0.005, 0.3, worst) for b in BRIGHTNESS})
    return {(s, a): row for s in "12" for a in "XYZ"}


def test_markdown_tables_beside_the_thesis_and_their_verdict():
    text, ok = markdown_tables(_results(0.02), shapes={"2": [None, None]})
    print(text)
    assert ok and "**Table 4.9 — complement rotated clockwise by r°**" in text and "| r = 40 |" in text
    assert "| 1 | X − X̂ | ours μ | 0.0100 |" in text and "| | | thesis μ | 0.0704 | 0.0684 |" in text
    assert text.count("ours μ, worst shape") == 6                  # sample 2 only: it has two shapes
    _, ok = markdown_tables(_results(0.5))                          # the worst shape above the thesis
    assert not ok


def test_a_small_reproduction_aligns_the_rotated_complements():
    n, mask = sphere_normals(40, dtype=torch.float64)
    n, mask = F.pad(n[None], (8,) * 4), F.pad(mask[None, None], (8,) * 4)
    pigment = F.interpolate(torch.rand(1, 1, 6, 6, generator=torch.Generator().manual_seed(0), dtype=torch.float64),
                            size=(56, 56), mode="bicubic").clamp_min(0)
    shapes = {"2": [("sphere", n * mask, mask, pigment_albedo(pigment) * mask)]}
    results = gradient_tables(shapes, angles=(8,), brightness=(1.1,), progress=False)
    print(results)
    assert set(results) == {("2", "X"), ("2", "Y"), ("2", "Z")}
    for row in results.values():
        for after, _, _, before, _ in row.values():
            assert after < 0.5 * before, row                          # aligned well below the unaligned error
    text, _ = markdown_tables(results, (8,), (1.1,), shapes)
    assert "| r = 8 |" in text and "| b = 1.1 |" in text
