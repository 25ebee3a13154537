"""What :func:`~torchskin.align.align_capture` returns: the aligned frames, their flows, E_align
before and after (eqs 4.17–4.18), the failures, and the flash step's fitted quantities."""
from __future__ import annotations

from dataclasses import dataclass, field

from torch import Tensor

from torchskin.align.frames import PAIRS, uv_norm
from torchskin.align.metrics import AlignmentScores, alignment_error
from torchskin.io import markdown_table

# a pair whose median relative residual of C ≈ a X + b X̂ exceeds this is not a complementary pair
MAX_PATTERN_RESIDUAL = 0.25
# nor one whose gains a and b are both below this: X and X̂ add up to more than C. A concave tone
# curve f (gamma, sRGB, Reinhard) has f(x) + f(y) > f(x + y), and its pairs fit C with small
# residuals through gains both well below 1; linear frames at one exposure give gains near 1, and
# a brighter or dimmer frame moves one gain only
MIN_PATTERN_GAIN = 0.9


@dataclass
class AlignedCapture:
    """What :func:`~torchskin.align.align_capture` returns; every tensor keeps the batch ``B`` of the input.

    - ``images``: the frames in C's frame. Flash frames are also color-corrected into the
      LEDs' color space (``T I + c``).
    - ``flows``: per frame ``(B, 2, H, W)`` with ``warp(input frame, flow) = aligned frame``
      (the warp convention; zero for ``C``).
    - ``before`` / ``after``: per frame :class:`~torchskin.align.AlignmentScores` (eqs 4.17–4.18)
      of the unaligned and the aligned frame against its reference: for X the pair
      (A = X, B = C − g X̂), for X̂ the same pair, for a flash frame the rendered flash view
      (A = s · fall-off · rendering, B = the color-corrected frame; ``flash_co`` compares the
      specular-invariant UV magnitude, since its highlights are not in the rendering).
    - ``failed``: per frame ``(B,)`` bool — the flow is not finite, the error after is above
      ``max_error``, or alignment made the error worse. Check it: a failed frame is returned
      warped all the same.
    - ``gains``: complement gains g per pair ``(B,)``; ``pattern_gains``: per pair ``(B, 2)`` the
      gains (a, b) of C ≈ a X + b X̂ (robust least squares over the mask, on the aligned frames) and
      ``pattern_residual`` ``(B,)`` their median relative residual; :meth:`problems` says in words
      when it exceeds :data:`MAX_PATTERN_RESIDUAL` or both gains are below :data:`MIN_PATTERN_GAIN`;
      ``color_transform``: ``(T, c)`` used for the flash; ``flash_scale``/``flash_falloff``: per
      flash frame ``(B,)``.
    - ``normals``, ``albedo``, ``valid``: from the aligned gradients; ``rendering``: the flash
      view rendered from them (LED color space, before scale and fall-off);
      ``flash_reference``: per flash frame s · fall-off · rendering, its reference for E_align;
      :meth:`alignment_errors` recomputes ``after`` over another mask.
    """

    images: dict[str, Tensor]
    flows: dict[str, Tensor]
    before: dict[str, AlignmentScores]
    after: dict[str, AlignmentScores]
    failed: dict[str, Tensor]
    mask: Tensor
    gains: dict[str, Tensor] = field(default_factory=dict)
    color_transform: tuple[Tensor, Tensor] | None = None
    flash_scale: dict[str, Tensor] = field(default_factory=dict)
    flash_falloff: dict[str, Tensor] = field(default_factory=dict)
    normals: Tensor | None = None
    albedo: Tensor | None = None
    valid: Tensor | None = None
    rendering: Tensor | None = None
    flash_reference: dict[str, Tensor] = field(default_factory=dict)
    source_color: Tensor | None = None
    pattern_gains: dict[str, Tensor] = field(default_factory=dict)
    pattern_residual: dict[str, Tensor] = field(default_factory=dict)

    def problems(self, item: int = 0) -> list[str]:
        """What makes batch ``item``'s capture unusable beyond a failed frame, in words: the pairs whose
        frames do not add up to C (a median relative residual of C ≈ a X + b X̂ above
        :data:`MAX_PATTERN_RESIDUAL`, or gains a and b both below :data:`MIN_PATTERN_GAIN`)."""
        out = []
        for g, c in PAIRS:
            if g not in self.pattern_residual:
                continue
            residual = float(self.pattern_residual[g][item])
            a, b = self.pattern_gains[g][item].tolist()
            if residual > MAX_PATTERN_RESIDUAL:
                out.append(f"{g} and {c} do not add up to C: median residual {100 * residual:.0f} % — tone-mapped "
                           "frames (sRGB JPEG?) or other light")
            elif max(a, b) < MIN_PATTERN_GAIN:
                out.append(f"{g} and {c} add up to more than C: C ≈ {a:.2f}·{g} + {b:.2f}·{c}, both gains below "
                           f"{MIN_PATTERN_GAIN} — tone-mapped frames (gamma, sRGB JPEG?), C at a shorter exposure, "
                           "or other light")
        return out

    def alignment_errors(self, mask: Tensor, threshold: float = 15.0) -> dict[str, AlignmentScores]:
        """E_align of every aligned frame against its reference (as in ``after``) over another ``mask``
        ``(B or 1, 1, H, W)`` — e.g. the subject without its silhouette."""
        out = {}
        C = self.images["C"]
        for g_name, c_name in PAIRS:
            if g_name in self.gains:
                B = C - self.gains[g_name][:, None, None, None] * self.images[c_name]
                out[g_name] = out[c_name] = alignment_error(self.images[g_name], B, mask, threshold)
        for name, ref in self.flash_reference.items():
            al = self.images[name]
            if name == "flash_co":
                ref, al = uv_norm(ref, self.source_color), uv_norm(al, self.source_color)
            out[name] = alignment_error(ref, al, mask, threshold)
        return out

    def report(self, item: int = 0) -> str:
        """A Markdown table of E_align (μ and σ of eq 4.18) before/after for batch ``item``: one row per
        gradient pair (a gradient and its complement share the pair's E_align) and per flash frame."""
        body = []
        complements = {c: g for g, c in PAIRS}
        for name, after in self.after.items():
            if name in complements:
                continue
            b = self.before[name]
            pair = name + "c" if name + "c" in self.after else None
            bad = bool(self.failed[name][item]) or (pair is not None and bool(self.failed[pair][item]))
            body.append([f"{name}, {pair} (pair)" if pair else name,
                         f"{float(b.e_align[item]):.4f} ± {float(b.e_align_std[item]):.4f}",
                         f"{float(after.e_align[item]):.4f} ± {float(after.e_align_std[item]):.4f}",
                         "**failed**" if bad else "yes"])
        lines = [markdown_table(["frame", "E_align before (μ ± σ)", "E_align after (μ ± σ)", "aligned"], body)]
        notes = []
        for name in self.flash_scale:
            notes.append(f"- {name}: scale {float(self.flash_scale[name][item]):.4g}, "
                         f"fall-off k {float(self.flash_falloff[name][item]):.4g}")
        for name, g in self.gains.items():
            notes.append(f"- complement gain {name}: {float(g[item]):.4f}")
        for name, (a, b) in ((n, g[item].tolist()) for n, g in self.pattern_gains.items()):
            notes.append(f"- pattern gains {name}: C ≈ {a:.4f}·{name} + {b:.4f}·{name}c, median residual "
                         f"{100 * float(self.pattern_residual[name][item]):.1f} %")
        notes += [f"- **not complementary:** {p}" for p in self.problems(item)]
        return "\n".join(lines + ([""] + notes if notes else [])) + "\n"
