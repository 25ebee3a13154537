"""A synthetic face cohort with a known answer: the thesis's Table 5.1 subjects,
analytic (or Yale B02) faces, skin parameters per region and channel with a planted age effect,
rendered on the light stage and written as a capture dataset with ``truth.csv`` beside it."""
from __future__ import annotations

import math
import os
import sys
from dataclasses import replace
from pathlib import Path
from typing import Mapping, Sequence

import torch
import torch.nn.functional as F
from torch import Tensor

from ..capture.motion import move_capture
from ..capture import Flash, LightStage, Materials, render_capture
from ..capture.rig import sensor_noise
from ..capture.stage import GRADIENTS
from ..capture.skin_color import pigment_albedo
from ..capture.photometry import photometric_stereo
from ..errors import ConfigError
from ..io import csv_text
from ..models import build_model, study_policy
from ..models.directions import Directions
from ..protocol import AGE_RANGES, RGB, TABLE_5_1_AGES, TABLE_5_1_SKIN
from .cohort_options import FACES, CohortOptions
from .dataset import REQUIRED_COLUMNS, DatasetWriter, parse_row
from .face_shape import REGION_NAMES, FaceShape, render_face
from .regions import automatic_regions

# the oldest age drawn for Table 5.1's open-ended group "50 >"
OLDEST_AGE = 65

_HELD_N = study_policy("rh-exponential").fixed["n"]
# skin of the layered models per channel (R, G, B), shifted by skin type t (per type away from 3),
# by region, and jittered per subject (±subject) and per region/channel (±local); every value
# stays inside the study's fitting ranges (conventions: Faces and age: slope ≤ 2, β ∈ [0.01, 1], a ∈ [0, 1]); n is the value
# the study holds (its study_policy)
LAYERED_SKIN = {
    "slope": {"base": (0.30, 0.33, 0.36), "type": -0.01, "subject": 0.05, "local": 0.015, "clamp": (0.05, 1.9),
              "region": {"forehead": 0.0, "left_cheek": 0.03, "right_cheek": 0.03, "nose": -0.05}},
    "beta": {"base": (0.70, 0.60, 0.50), "type": -0.05, "subject": 0.08, "local": 0.02, "clamp": (0.05, 0.95),
             "region": {"nose": -0.05}},
    "absorption": {"base": (0.20, 0.35, 0.45), "type": 0.07, "subject": 0.08, "local": 0.02, "clamp": (0.02, 0.95),
                   "region": {}},
    "n": {"base": (_HELD_N,) * 3, "type": 0.0, "subject": 0.0, "local": 0.0, "clamp": (1.3, 1.5), "region": {}},
}


def skin_color(skin_type: int) -> tuple[float, float, float]:
    """Diffuse color (R, G, B) of a Fitzpatrick skin type 1–6: the rig's melanin-like pigment
    (:func:`~torchskin.capture.skin_color.pigment_albedo`) at optical depth 0.25 per type above 1.

    Example:
        >>> [round(c, 3) for c in skin_color(1)], skin_color(5)[2] < skin_color(2)[2]
        ([0.8, 0.6, 0.5], True)
    """
    rgb = pigment_albedo(torch.full((1, 1, 1, 1), 0.25 * (int(skin_type) - 1), dtype=torch.float64))
    return tuple(float(v) for v in rgb.flatten())


def table_5_1_cohort(subjects: int | None = None, seed: int = 0) -> list[dict]:
    """Rows ``subject, age, gender, skin_type, cosmetics`` with the counts of Table 5.1.

    48 subjects (the default) reproduce both halves of the table exactly; another number draws
    rows of it in turn (in a seeded order), so proportions stay close.

    Example:
        >>> rows = table_5_1_cohort()
        >>> len(rows), sum(r["gender"] == "M" for r in rows), sum(r["cosmetics"] == "yes" for r in rows)
        (48, 23, 16)
    """
    g = torch.Generator().manual_seed(seed)
    template = []
    for gender, counts in TABLE_5_1_AGES.items():
        groups = [i for i, c in enumerate(counts) for _ in range(c)]
        kinds = []
        for skin, (m, mc, f, fc) in TABLE_5_1_SKIN.items():
            plain, cream = (m, mc) if gender == "M" else (f, fc)
            kinds += [(skin, "no")] * plain + [(skin, "yes")] * cream
        order = torch.randperm(len(kinds), generator=g).tolist()
        template += [(gender, groups[i], *kinds[order[i]]) for i in range(len(groups))]
    n = len(template) if subjects is None else int(subjects)
    if n < 1:
        raise ValueError(f"subjects: expected at least 1, got {n}")
    order = torch.randperm(len(template), generator=g).tolist() if n != len(template) else range(len(template))
    picks = [template[order[i % len(template)]] for i in range(n)]
    rows = []
    for i, (gender, group, skin, cosmetics) in enumerate(picks):
        lo, hi = AGE_RANGES[group]
        hi = OLDEST_AGE if hi is None else hi
        age = lo + int(torch.randint(0, hi - lo + 1, (), generator=g))
        rows.append({"subject": f"S{i + 1:03d}", "age": age, "gender": gender, "skin_type": skin,
                     "cosmetics": cosmetics})
    return rows


def _uniform(g: torch.Generator, half: float) -> float:
    return (float(torch.rand((), generator=g, dtype=torch.float64)) * 2 - 1) * half


def skin_parameters(model_name: str, row: Mapping, age_effect: Mapping[str, float], cosmetics_smoothing: float,
                    g: torch.Generator) -> dict[str, Tensor]:
    """Planted free parameters ``(regions, channels)`` of one subject.

    The layered models use :data:`LAYERED_SKIN`; any other model draws each parameter in the
    middle of its bounds. ``age_effect`` adds ``k`` per decade above 20 to a parameter;
    cosmetics scale the model's roughness (:func:`~torchskin.models.study_policy`) by ``1 − cosmetics_smoothing``.
    """
    model = build_model(model_name)
    age, skin = float(row["age"]), int(row["skin_type"])
    out = {}
    for spec in model.free_specs():
        table = LAYERED_SKIN.get(spec.name) if model_name.startswith(("rh-", "absorptive-")) else None
        if table is None:
            span = spec.upper - spec.lower
            table = {"base": (spec.lower + 0.4 * span,) * 3, "type": 0.0, "subject": 0.1 * span, "local": 0.02 * span,
                     "clamp": (spec.lower + 0.05 * span, spec.upper - 0.05 * span), "region": {}}
        shift = table["type"] * (skin - 3) + _uniform(g, table["subject"])
        vals = torch.empty(len(REGION_NAMES), len(RGB), dtype=torch.float64)
        for r, region in enumerate(REGION_NAMES):
            for c in range(len(RGB)):
                vals[r, c] = table["base"][c] + table["region"].get(region, 0.0) + shift + _uniform(g, table["local"])
        vals = vals + age_effect.get(spec.name, 0.0) * (age - 20) / 10
        if spec.name == study_policy(model_name).roughness and row["cosmetics"] == "yes":
            vals = vals * (1 - cosmetics_smoothing)
        lo, hi = table["clamp"]
        out[spec.name] = vals.clamp(max(lo, spec.lower), min(hi, spec.upper))
    return out


def _yale_face(data_root, size: int) -> tuple[Tensor, Tensor, Tensor]:
    """Normals, skin mask and an albedo pattern of Yale B02 by photometric stereo, resized to ``size`` rows."""
    from ..data.photometric import load_yale

    root = Path(data_root if data_root is not None else os.environ.get("TORCHSKIN_DATA", "")) / "yaleB02"
    if not (root / "yaleB02_P00A+000E+00.pgm").is_file():
        raise FileNotFoundError(f"face='yaleB02': no Yale B02 images in {root} (pass data_root= or set TORCHSKIN_DATA)")
    ys = load_yale(root, torch.float64)
    n, albedo, valid = photometric_stereo(ys.images[None], ys.lights, shadow=0.05, highlight=0.99)
    H, W = n.shape[-2:]
    out = (size, max(16, round(size * W / H)))
    n = F.interpolate(n, size=out, mode="bilinear", align_corners=False)
    n = n / torch.linalg.vector_norm(n, dim=1, keepdim=True).clamp_min(1e-12)
    rho = F.interpolate(albedo, size=out, mode="bilinear", align_corners=False)[0, 0]
    ok = F.interpolate(valid.double(), size=out, mode="bilinear", align_corners=False)[0, 0] > 0.99
    rho = rho / rho[ok].quantile(0.9)
    skin = ok & (rho > 0.55) & (n[0, 2] > 0.05)
    return n[0] * ok, skin[None], rho.clamp(0, 1).expand(3, *out)


def _is_synthetic(folder: Path) -> bool:
    import yaml

    try:
        meta = yaml.safe_load((folder / "dataset.yaml").read_text())
    except (OSError, yaml.YAMLError):
        return False
    return isinstance(meta, dict) and "synthetic" in meta


# peak bytes per pixel of one subject while it renders (frames, normals, masks and their intermediates)
RENDER_BYTES_PER_PIXEL = 6000


def check_render_memory(size: int, subjects: int, batch: int = 8, name: str = "size") -> None:
    """Refuse (:class:`~torchskin.errors.ConfigError` naming ``name``) a :func:`synthetic_cohort` of
    ``size``-pixel faces whose rendering, ``batch`` subjects at once, would need more than half of
    this machine's memory; nothing is checked where the memory cannot be read."""
    try:
        limit = os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return
    at_once = min(batch, subjects)
    need = RENDER_BYTES_PER_PIXEL * size ** 2 * at_once
    if need > limit / 2:
        raise ConfigError(f"{name}: {size} px needs about {need / 2 ** 30:.1f} GiB to render the cohort "
                          f"({at_once} subjects at once); the limit is half of this machine's "
                          f"{limit / 2 ** 30:.1f} GiB memory")


def synthetic_cohort(out_dir, options: CohortOptions | None = None, *, rows: Sequence[Mapping] | None = None,
                     write_normals: bool = True, data_root=None, overwrite: bool = True,
                     progress: bool | None = None) -> Path:
    """Render a cohort and write it as a capture dataset (``out_dir``) with ``truth.csv``.

    Args:
        options: :class:`CohortOptions` (default: the Table 5.1 cohort of 48 subjects, 112 px).
        rows: rows ``subject, age, gender, skin_type, cosmetics`` to render as given instead of
            ``options.subjects`` Table 5.1 rows.
        write_normals: also store the true normal map (else curves use the gradient-frame normals,
            biased by the 40-LED dome).
        data_root: the folder holding ``yaleB02/`` for ``options.face = "yaleB02"`` (default
            ``TORCHSKIN_DATA``).
        overwrite: replace ``out_dir`` when it holds an earlier synthetic cohort (a folder holding
            anything else is never replaced).
        progress: a progress bar (default: on a TTY).

    Returns:
        ``out_dir``. The dataset's ``truth.csv`` holds, per subject × region × channel, the model,
        every planted parameter and the skin color; ``dataset.yaml`` the settings used.
    """
    o = options or CohortOptions()
    if o.face not in FACES:
        raise ValueError(f"face: expected 'analytic' or 'yaleB02', got {o.face!r}")
    if not 0 <= o.cosmetics_smoothing <= 1:
        raise ValueError(f"cosmetics_smoothing: expected a value in [0, 1], got {o.cosmetics_smoothing}")
    age_effect = _age_effect(o.model, o.age_effect)
    target = Path(out_dir)
    if target.is_dir() and any(target.iterdir()) and not _is_synthetic(target):
        raise FileExistsError(f"{target}: exists and is not a synthetic cohort; refusing to replace it")
    subjects = _cohort_rows(o.subjects if rows is None else rows, o.seed)
    from tqdm.auto import tqdm

    show = sys.stderr.isatty() if progress is None else progress
    stage = LightStage.dome(flash_offset=(0.0, 0.0))
    yale = _yale_geometry(data_root, o.size) if o.face == "yaleB02" else None
    settings = {"synthetic": {"model": o.model, "age_effect": age_effect, "cosmetics_smoothing": o.cosmetics_smoothing,
                              "face": o.face, "size": o.size, "seed": o.seed, "read_noise": o.read_noise,
                              "shot_noise": o.shot_noise, "flash_falloff": o.flash_falloff, "motion": o.motion,
                              "motion_pixels": o.motion_pixels if o.motion else 0.0, "leds": 40}}
    with DatasetWriter(target, stage.flash_direction.tolist(), "synthetic cohort (torchskin.faces.synthetic_cohort)",
                       o.bits, overwrite=overwrite, extra=settings) as writer, \
            tqdm(total=len(subjects), desc="render cohort", unit="subject", disable=not show) as bar:
        records = _render_cohort(writer, stage, subjects, replace(o, age_effect=age_effect), yale,
                                 write_normals, bar.update)
        writer.add_file("truth.csv", csv_text(records))
    return target


def _render_cohort(writer, stage: LightStage, rows: list[dict], o: CohortOptions, yale, write_normals: bool,
                   advance) -> list[dict]:
    """Render ``rows`` ``o.batch`` subjects at a time into ``writer`` (``o.age_effect`` resolved to
    ``{parameter: k}``), calling ``advance(subjects)`` after each batch; the rows of ``truth.csv``."""
    g = torch.Generator().manual_seed(o.seed)
    records = []
    for start in range(0, len(rows), o.batch):
        chunk = rows[start:start + o.batch]
        geos, params = _draw_subjects(chunk, o.model, o.age_effect, o.cosmetics_smoothing, o.size, yale, g)
        colors = torch.tensor([skin_color(int(r["skin_type"])) for r in chunk], dtype=torch.float64)
        models, exposure = _channel_models(o.model, params, colors)
        cap = _render_chunk(stage, geos, models, colors, exposure, o.flash_falloff)
        if o.motion is not None and o.motion_pixels > 0:
            cap = move_capture(cap, o.motion, o.motion_pixels, seed=o.seed * 7919 + start,
                               frames=tuple(n for n in GRADIENTS if n != "C"))
        noisy = sensor_noise(cap.images, o.read_noise, o.shot_noise,
                             torch.Generator().manual_seed(o.seed * 7919 + start))
        for b, row in enumerate(chunk):
            writer.add(row, _subject_frames({k: v[b] for k, v in noisy.items()}, geos[b], write_normals))
            records += _truth_records(row, o.model, params[b], colors[b])
        advance(len(chunk))
    return records


def _age_effect(model: str, age_effect: float | Mapping[str, float]) -> dict[str, float]:
    """``{parameter: k per decade}``: a number is the model's roughness parameter's."""
    if not isinstance(age_effect, (int, float)):
        return dict(age_effect)
    name = study_policy(model).roughness
    if name is None and age_effect:
        raise ValueError(f"age_effect: model {model!r} has no roughness parameter; pass a dict")
    return {name: float(age_effect)} if name else {}


def _cohort_rows(subjects, seed: int) -> list[dict]:
    """The subjects to render, as parsed dataset rows."""
    if subjects is None or isinstance(subjects, int):
        rows = table_5_1_cohort(subjects, seed)
    else:
        rows = [dict(r) for r in subjects]
    if not rows:
        raise ValueError("subjects: no rows")
    for i, row in enumerate(rows):
        missing = [c for c in REQUIRED_COLUMNS if c not in row]
        if missing:
            raise ValueError(f"subjects[{i}]: missing {', '.join(missing)}")
        rows[i] = {**row, **parse_row({k: str(v) for k, v in row.items()}, i + 1, Path("subjects"))}
    return rows


def _yale_geometry(data_root, size: int) -> tuple[Tensor, Tensor, Tensor, Tensor, Tensor]:
    """Yale B02's ``(normals, head, skin, regions, albedo)``, its regions the automatic ones of a
    Lambertian rendering."""
    normals, skin, albedo = _yale_face(data_root, size)
    labels = automatic_regions(albedo[:1] * normals[2:3].clamp_min(0), normals, skin, subject="yaleB02").labels
    return normals, skin, skin, labels, albedo


def _draw_subjects(chunk, model: str, age_effect, cosmetics_smoothing: float, size: int, yale, g: torch.Generator):
    """Per subject of ``chunk``: its geometry ``(normals, head, skin, regions, albedo)`` and its planted
    parameters (drawn from ``g`` subject by subject, face before skin)."""
    geos, params = [], []
    for row in chunk:
        if yale is None:
            geo = render_face(FaceShape().varied(g), size)
            geos.append((geo.normals, geo.head, geo.skin, geo.regions, geo.albedo))
        else:
            geos.append(yale)
        params.append(skin_parameters(model, row, age_effect, cosmetics_smoothing, g))
    return geos, params


def _channel_models(model: str, params: Sequence[Mapping[str, Tensor]], colors: Tensor) -> tuple[list, Tensor]:
    """One model per channel, batched over (subject, region label), and each subject's exposure:
    its brightest region and channel reaches 0.8 in the flash frame."""
    B = len(params)
    models, peaks = [], []
    d0 = Directions.from_angles(torch.zeros(1), torch.zeros(1), torch.full((1,), math.pi))
    for c in range(len(RGB)):
        m = build_model(model, batch_shape=(B * (len(REGION_NAMES) + 1),), dtype=torch.float32)
        values = {}
        for k in params[0]:
            per = torch.stack([p[k][:, c] for p in params])            # (B, regions)
            per = torch.cat([per.mean(1, keepdim=True), per], 1)      # label 0 (other skin): the mean
            values[k] = per.reshape(-1)
        m.set(**values)
        models.append(m)
        with torch.no_grad():  # the flash radiance peaks at θ = 0 (retro-reflection)
            peak = m.evaluate({k: v[:, None] for k, v in m.physical().items()}, d0)[:, 0]
        peaks.append(peak.double().view(B, -1).amax(1) * colors[:, c])
    return models, 0.8 / torch.stack(peaks, 1).amax(1)


def _render_chunk(stage: LightStage, geos, models, colors: Tensor, exposure: Tensor, flash_falloff: float):
    """The subjects' capture, every channel shaded by its own model in one render, as one color
    frame per image (float64)."""
    normals = torch.stack([x[0] for x in geos]).float()
    head = torch.stack([x[1] for x in geos])
    labels = torch.stack([x[3] for x in geos])
    labels = labels + torch.arange(len(geos))[:, None, None] * (len(REGION_NAMES) + 1)
    albedo = torch.cat([torch.stack([x[4][c:c + 1] for x in geos]) * (colors[:, c] * exposure)[:, None, None, None]
                        for c in range(len(models))], 1)
    cap = render_capture(stage, normals, albedo.float(), head, materials=Materials(model=models, regions=labels,
                         specular=None), flash=Flash(falloff=flash_falloff))
    # the channels are one color frame: moved together, then the sensor noise is added
    return replace(cap, images={k: cap.images[k].double() for k in GRADIENTS + ("flash_cross",)})


def _subject_frames(out: dict[str, Tensor], geo, write_normals: bool) -> dict[str, Tensor]:
    """One subject's frames as stored: the gradients exposed to 0.85 at their brightest in ``C``."""
    gain = 0.85 / float(out["C"].amax().clamp_min(1e-12))
    for k in GRADIENTS:
        out[k] = (out[k] * gain).clamp(0, 1)
    out["flash_cross"] = out["flash_cross"].clamp(0, 1)
    out["mask"] = geo[2]
    out["regions"] = geo[3]
    if write_normals:
        out["normals"] = geo[0]
    return out


def _truth_records(row: Mapping, model: str, params: Mapping[str, Tensor], colors: Tensor) -> list[dict]:
    """The rows of ``truth.csv`` of one subject: per region × channel, every planted parameter."""
    records = []
    for r, region in enumerate(REGION_NAMES):
        for c, ch in enumerate(RGB):
            rec = {"subject": row["subject"], "region": region, "channel": ch, "model": model,
                   "age": row["age"], "skin_type": row["skin_type"], "cosmetics": row["cosmetics"]}
            rec.update({k: round(float(v[r, c]), 6) for k, v in params.items()})
            rec["color"] = round(float(colors[c]), 6)
            records.append(rec)
    return records
