"""``JointAgeModule``: per-subject physics parameters and an age head, trained together.

The physics model (a :class:`~torchskin.models.ScatteringModel` of batch shape
(subjects, regions, channels)) *is* a set of learnable parameters of this module.
Loss on a batch of training subjects = rendering loss of their curves (the fitting
engine's :class:`~torchskin.fitting.losses.CurveLoss`, masked and weighted) + λ · age
loss. No label leak: the physics of validation and test subjects is the rendering fit
alone (from ``fit``, then frozen), so their ages never reach a gradient; the head
classifies them as it would a new subject.

A checkpoint holds everything the module needs (:meth:`JointAgeModule.load_from_checkpoint`
alone rebuilds it): the physics of the subjects trained on, the head, the feature
normalization and the layout (subjects, regions, channels) they were built for. Predicting
(:meth:`JointAgeModule.predict_step`) fits the physics of *new* subjects to their curves with
the module's fit settings, head frozen; those physics are not stored in the checkpoint.

A curve without the points to fit (:func:`~torchskin.fitting.coverage.no_signal`: a region with
no data, or too few angle bins) has no physics: the model keeps its defaults there, and the head
never sees them. Its features are masked (entered as the training mean, 0 once standardized),
and :meth:`JointAgeModule.predict_step` reports them per subject (``missing``).
"""
from __future__ import annotations

import io
import pickle
from pathlib import Path
from typing import Sequence

import pytorch_lightning as pl
import torch
from torch import Tensor, nn
from torchmetrics import MeanAbsoluteError, MeanMetric
from torchmetrics.classification import MulticlassAccuracy

from ..errors import ConfigError, InputError
from ..fitting import fit
from ..fitting.coverage import no_signal
from ..fitting.losses import CurveLoss, normalize, normalize_data
from ..fitting.metrics import delta_rms
from ..fitting.objective import Objective
from ..fitting.space import SearchSpace
from ..measurements import Measurements
from ..models.registry import build_model, study_policy
from ..faces.age_groups import AGE_GROUPS
from .heads import HEADS, build_head, ordinal_to_log_probs
from .splits import age_group_index

AGE_LOSSES = ("ce", "mse")


LAYOUT_KEY = "joint_layout"
STAGES = ("val", "test")
CHECKPOINT_KEYS = ("state_dict", "hyper_parameters", LAYOUT_KEY)


def stage_metrics() -> nn.ModuleDict:
    """The epoch metrics of one stage (torchmetrics: pooled over batches and, under DDP, over ranks).

    ``balanced_accuracy`` is the macro-averaged recall over the study's age groups (conventions: Faces and age; torchmetrics'
    ``MulticlassAccuracy(average="macro")``): a group neither present nor predicted is left out,
    one predicted but absent counts with recall 0. ``mae`` is in years; ``delta_rms`` the mean
    Δ_RMS per curve, ``render_loss`` the mean rendering loss per subject.
    """
    metrics = nn.ModuleDict({"balanced_accuracy": MulticlassAccuracy(len(AGE_GROUPS), average="macro"),
                             "mae": MeanAbsoluteError(), "delta_rms": MeanMetric(), "render_loss": MeanMetric()})
    for m in metrics.values():
        m.set_dtype(torch.float64)
    return metrics


class JointAgeModule(pl.LightningModule):
    """Joint physics + age model on a :class:`~torchskin.training.FaceCurvesDataModule`.

    The physics and the head are built in :meth:`configure_model` from the trainer's data
    module (physics fitted to every subject's curves, head initialized, features standardized
    over the training subjects), or from a checkpoint's layout by :meth:`load_from_checkpoint`.

    Args:
        model: registry name of the scattering model (default the absorptive Exponential).
        features: physics parameters the head sees (standardized over the training subjects).
        head: ``"linear"``, ``"mlp"`` (one hidden layer of ``hidden``) or ``"ordinal"``.
        age_loss: ``"ce"`` (cross-entropy over the study's age groups) or ``"mse"`` (on age).
        lam: λ, the weight of the age loss beside the rendering loss (whose scale is the
            squared normalized residual, ~1e-4 per curve for skin; a large λ bends the
            training subjects' physics away from what held-out subjects get).
        normalization: of the rendering loss and the physics fits (``"scale"``, conventions: Faces and age).
        bounds: fit ranges of the physics fits (default the model's ``study_bounds``, conventions: Faces and age);
            fixed: values held fixed (default the model's ``study_fixed``: n = 1.37 in the layered
            models, which the flash curves barely constrain).
        init_fit: start the physics at the batched ``fit`` (else at the model's defaults).
        fit_method: method of the physics fits (the initial one and that of predicted subjects).
        lr, physics_lr, weight_decay: Adam's settings for the head and for the physics. The weight
            decay, on the head only, is what keeps a 36-feature head on ~30 subjects from memorising
            them; it is relative to the age loss: as the head's only loss is λ · age loss, its Adam
            group decays by λ · ``weight_decay`` (else a small λ would leave the decay alone to
            drive the head, to zero).
        balanced: weight the age groups by inverse frequency among the training subjects
            (as ``class_weight="balanced"`` in scikit-learn), so that the minority groups count;
            a batch's age loss is the mean of its weighted losses (the weights average 1 over the
            training subjects), so a batch split across DDP ranks has the mean of their losses.

    Attributes:
        layout: ``{"subjects": S, "regions": [...], "channels": [...]}`` once built (None before).
        has_curve: ``(S, R, C)`` bool buffer once built: the subjects' curves with data to fit; the
            features of the others are masked in the head.
    """

    def __init__(self, model: str = "absorptive-exponential", features: list[str] = ("slope", "beta", "absorption"),
                 head: str = "linear", hidden: int = 16, age_loss: str = "ce", lam: float = 1e-3,
                 normalization: str = "scale", bounds: dict | None = None, fixed: dict | None = None,
                 init_fit: bool = True, fit_method: str = "gradient", lr: float = 0.05, physics_lr: float = 1e-3,
                 weight_decay: float = 20.0, balanced: bool = True):
        super().__init__()
        if age_loss not in AGE_LOSSES:
            raise ConfigError(f"age_loss: expected one of {AGE_LOSSES}, got {age_loss!r}")
        if head not in HEADS:
            raise ConfigError(f"head: expected one of {HEADS}, got {head!r}")
        if lam < 0:
            raise ConfigError(f"lam: expected λ ≥ 0, got {lam}")
        if head == "ordinal" and age_loss != "ce":
            raise ConfigError("head 'ordinal' predicts age groups: use age_loss 'ce'")
        self.save_hyperparameters()
        self.features = tuple(features)
        probe = build_model(model)
        unknown = [f for f in self.features if f not in probe.parameter_names()]
        if unknown:
            raise ConfigError(f"features: {unknown} are not parameters of {model} ({probe.parameter_names()})")
        self.render_loss = CurveLoss(normalization)
        self.physics: nn.Module | None = None
        self.head: nn.Module | None = None
        self.layout: dict | None = None
        self.metrics = nn.ModuleDict({stage: stage_metrics() for stage in STAGES})

    # ---- building: from the data, or from a checkpoint's layout ---------------------------------------
    def configure_model(self) -> None:
        if self.physics is not None or self._trainer is None:
            return     # built already, or loading a checkpoint (on_load_checkpoint builds)
        dm = self.trainer.datamodule
        if getattr(dm, "tensors", None) is None:
            raise ConfigError("JointAgeModule: needs a FaceCurvesDataModule to build from, or a trained module "
                             "(JointAgeModule.load_from_checkpoint) to predict with")
        # resuming from a checkpoint: the state dict brings every value, skip the fit
        resuming = self.trainer.ckpt_path is not None
        self.build(dm.tensors, dm.train_index, dm.regions, dm.channels, init_fit=not resuming)

    def fit_settings(self) -> dict:
        """The keyword arguments of :func:`torchskin.fitting.fit` for this module's physics fits."""
        hp = self.hparams
        probe = build_model(hp.model)
        fixed = dict(study_policy(hp.model).fixed if hp.fixed is None else hp.fixed)
        bounds = {k: v for k, v in (hp.bounds or study_policy(hp.model).bounds).items()
                  if k in probe.free_names() and k not in fixed}
        return {"normalization": hp.normalization, "method": hp.fit_method, "bounds": bounds, "fixed": fixed,
                "starts": 1, "random_starts": 0}

    def fit_physics(self, tensors: dict[str, Tensor]):
        """The model fitted to curves ``tensors`` (radiance, angles, weight ``(B, R, C, K)``), with
        :meth:`fit_settings`; curves without data (:meth:`curves_with_data`) hold the model's defaults."""
        return fit(self.hparams.model, _measurements(tensors), **self.fit_settings()).model

    def curves_with_data(self, tensors: dict[str, Tensor]) -> Tensor:
        """``(B, R, C)`` bool: the curves of ``tensors`` that carry the points a fit with
        :meth:`fit_settings` needs (the fit's own rule, :func:`~torchskin.fitting.coverage.no_signal`)."""
        settings = self.fit_settings()
        data = _measurements(tensors)
        model = build_model(self.hparams.model, batch_shape=data.batch_shape, dtype=torch.float64)
        space = SearchSpace.build(model, settings["normalization"], settings["bounds"], settings["fixed"],
                                  like=data.radiance.to(torch.float64))
        obj = Objective(model, data, space, settings["normalization"])
        return ~no_signal(obj, len(space.names)).reshape(data.batch_shape)

    def feature_mask(self, has_curve: Tensor) -> Tensor:
        """``(B, R·C·F)`` bool, the features that come from a fitted curve, from ``has_curve (B, R, C)``."""
        return has_curve.unsqueeze(-1).expand(*has_curve.shape, len(self.features)).flatten(1)

    def build(self, tensors: dict[str, Tensor], train_index: Tensor, regions: Sequence[str],
              channels: Sequence[str], init_fit: bool | None = None) -> None:
        """Create the physics (fitted to every subject's curves), the head and the feature normalization.

        Args:
            tensors: a data module's ``tensors`` (curves ``(S, R, C, K)``, ``age``, ``group``).
            train_index: the training subjects (their physics learn; the others' stay frozen).
            regions, channels: the names of the curves' R regions and C channels.
            init_fit: fit the physics first (default the ``init_fit`` hyperparameter).
        """
        hp = self.hparams
        S = tensors["radiance"].shape[0]
        held_out = torch.ones(S, dtype=torch.bool)
        held_out[train_index] = False
        fitted = self.fit_physics(tensors) if (hp.init_fit if init_fit is None else init_fit) else None
        self._assemble({"subjects": S, "regions": list(regions), "channels": list(channels)}, held_out, fitted)
        self.has_curve.copy_(self.curves_with_data(tensors))
        train_index = torch.as_tensor(train_index)
        with torch.no_grad():
            f = self.raw_features(train_index)
        present = self.feature_mask(self.has_curve[train_index]).to(f.dtype)
        n = present.sum(0)
        mean = (f * present).sum(0) / n.clamp_min(1)
        var = (((f - mean) * present) ** 2).sum(0) / (n - 1).clamp_min(1)
        self.feature_mean.copy_(mean)
        # a feature fitted for fewer than two training subjects has no spread to standardize by
        self.feature_std.copy_(torch.where(n >= 2, var.sqrt().clamp_min(1e-6), torch.ones_like(var)))
        ages, groups = tensors["age"][train_index], tensors["group"][train_index]
        self.group_ages.copy_(torch.tensor([float(ages[groups == k].mean()) if bool((groups == k).any()) else g + 5.0
                                            for k, g in enumerate(AGE_GROUPS)], dtype=torch.float64))
        counts = torch.bincount(groups, minlength=len(AGE_GROUPS)).to(torch.float64)
        if hp.balanced:
            self.class_weight.copy_(torch.where(counts > 0, counts.sum() / (counts.clamp_min(1) * (counts > 0).sum()),
                                                torch.zeros_like(counts)))
        self.age_mean.copy_(ages.mean())
        self.age_std.copy_(ages.std().clamp_min(1.0))

    def _assemble(self, layout: dict, held_out: Tensor, physics=None) -> None:
        """Physics (``physics``, else the model's defaults), head and buffers of ``layout``'s shapes;
        the physics of ``held_out`` subjects frozen."""
        hp = self.hparams
        S, R, C = layout["subjects"], len(layout["regions"]), len(layout["channels"])
        fixed = self.fit_settings()["fixed"]
        if physics is None:
            physics = build_model(hp.model, batch_shape=(S, R, C), dtype=torch.float64)
            if fixed:
                physics.set(**fixed)
        for name in physics.free_names():
            physics.freeze(name, None if name in fixed else held_out.view(S, 1, 1))
        self.physics, self.layout = physics, layout
        F = R * C * len(self.features)
        groups = len(AGE_GROUPS)
        for name, value in (("feature_mean", torch.zeros(F)), ("feature_std", torch.ones(F)),
                            ("group_ages", torch.zeros(groups)), ("class_weight", torch.ones(groups)),
                            ("age_mean", torch.tensor(0.0)), ("age_std", torch.tensor(1.0))):
            self.register_buffer(name, value.to(torch.float64))
        self.register_buffer("has_curve", torch.ones(S, R, C, dtype=torch.bool))
        outputs = groups if hp.age_loss == "ce" else 1
        self.head = build_head(hp.head, F, outputs, hp.hidden, dtype=torch.float64)

    def on_save_checkpoint(self, checkpoint: dict) -> None:
        checkpoint[LAYOUT_KEY] = dict(self.layout)

    def on_load_checkpoint(self, checkpoint: dict) -> None:
        layout = checkpoint.get(LAYOUT_KEY)
        if layout is None:
            raise ConfigError(f"checkpoint: no {LAYOUT_KEY!r} record; it was not written by JointAgeModule")
        if "has_curve" not in checkpoint.get("state_dict", {}):
            raise ConfigError("checkpoint: no record of which subjects' curves had data (has_curve); it was "
                              "written by an earlier torchskin: train again")
        if self.physics is None:
            self._assemble(layout, torch.ones(layout["subjects"], dtype=torch.bool))
        elif layout != self.layout:
            raise ConfigError(f"checkpoint: built for {layout}, but the data module gives {self.layout}")

    # ---- the forward pieces -----------------------------------------------------------------------
    def features_of(self, params: dict[str, Tensor]) -> Tensor:
        """``(B, R·C·F)`` features from physical parameters ``(B, R, C)``, F = ``features``, not standardized."""
        return torch.stack([params[n] for n in self.features], -1).flatten(1)

    def raw_features(self, index: Tensor) -> Tensor:
        """The physics parameters the head sees, not yet standardized: ``(len(index), R·C·F)`` for
        subjects ``index``, F = ``features``."""
        return self.features_of(self.physics.physical(index))

    def head_outputs(self, features: Tensor, has_curve: Tensor) -> Tensor:
        """Head outputs from raw features ``(B, R·C·F)``, standardized here with the training subjects'
        statistics; the features of curves without data (``has_curve (B, R, C)`` False) enter as 0."""
        z = (features - self.feature_mean) / self.feature_std
        return self.head(torch.where(self.feature_mask(has_curve), z, torch.zeros_like(z)))

    def forward(self, index: Tensor) -> Tensor:
        """Head outputs for subjects ``index``: group logits (``ce``), cumulative logits (ordinal) or age (``mse``)."""
        return self.head_outputs(self.raw_features(index), self.has_curve[index])

    def age_outputs(self, out: Tensor) -> tuple[Tensor, Tensor]:
        """(group log-probabilities, predicted age) from head outputs; a regressing head's
        log-probabilities are those of its age's group (0 and −inf)."""
        hp = self.hparams
        if hp.age_loss == "mse":
            age = out[:, 0] * self.age_std + self.age_mean
            groups = age_group_index(age.detach())
            return nn.functional.one_hot(groups, len(AGE_GROUPS)).to(age.dtype).log(), age
        logp = ordinal_to_log_probs(out) if hp.head == "ordinal" else torch.log_softmax(out, -1)
        return logp, logp.exp() @ self.group_ages

    def _render(self, batch) -> tuple[Tensor, Tensor]:
        pred = self.physics(batch["theta_i"], batch["theta_s"], batch["phi_s"], index=batch["index"])
        valid = batch["weight"] > 0
        return pred, self.render_loss(pred, batch["radiance"], valid, batch["weight"])

    def _age_loss(self, out: Tensor, batch) -> Tensor:
        if self.hparams.age_loss == "mse":
            return nn.functional.mse_loss(out[:, 0], (batch["age"] - self.age_mean) / self.age_std)
        logp, _ = self.age_outputs(out)
        return nn.functional.nll_loss(logp, batch["group"], weight=self.class_weight, reduction="none").mean()

    # ---- Lightning hooks ----------------------------------------------------------------------------
    def training_step(self, batch, batch_idx):
        _, render = self._render(batch)
        age = self._age_loss(self(batch["index"]), batch)
        loss = render + self.hparams.lam * age
        n = batch["index"].numel()
        self.log_dict({"train_render_loss": render, "train_age_loss": age, "train_loss": loss},
                      on_step=False, on_epoch=True, batch_size=n, sync_dist=True)
        return loss

    def _evaluate(self, batch, stage: str) -> None:
        pred, render = self._render(batch)
        logp, age = self.age_outputs(self(batch["index"]))
        valid = batch["weight"] > 0
        mode = self.hparams.normalization
        dr = delta_rms(normalize_data(batch["radiance"], valid, mode),
                       normalize(pred, batch["radiance"], valid, batch["weight"], mode), valid)
        n = batch["index"].numel()
        m = self.metrics[stage]
        m["balanced_accuracy"].update(logp.argmax(-1), batch["group"])
        m["mae"].update(age.detach(), batch["age"])
        m["delta_rms"].update(dr.detach().flatten())
        m["render_loss"].update(render.detach(), n)
        for name, metric in m.items():
            self.log(f"{stage}_{name}", metric, on_step=False, on_epoch=True, batch_size=n)

    def validation_step(self, batch, batch_idx):
        self._evaluate(batch, "val")

    def test_step(self, batch, batch_idx):
        self._evaluate(batch, "test")

    def predict_step(self, batch, batch_idx=0, dataloader_idx=0) -> dict[str, Tensor]:
        """Age predictions for the (new) subjects of ``batch``: their physics are fitted to their
        curves with :meth:`fit_settings` (not kept, and not in the checkpoint), the head is as trained.

        Returns:
            ``index (B,)``, ``group (B,)`` (0–3, conventions: Faces and age), ``probabilities (B, 4)``, ``age (B,)``
            (the head's regressed age with ``age_loss="mse"``, else the groups' mean training ages
            weighted by the probabilities) and ``missing (B, R, C)`` bool, the curves without data
            whose features the head did not see.
        """
        curves = {k: batch[k] for k in ("theta_i", "theta_s", "phi_s", "radiance", "weight")}
        with torch.no_grad():
            physics = self.fit_physics(curves)
            has_curve = self.curves_with_data(curves)
            logp, age = self.age_outputs(self.head_outputs(self.features_of(physics.physical()), has_curve))
        return {"index": batch["index"], "group": logp.argmax(-1), "probabilities": logp.exp(), "age": age,
                "missing": ~has_curve}

    def configure_optimizers(self):
        hp = self.hparams
        return torch.optim.Adam([
            {"params": list(self.physics.parameters()), "lr": hp.physics_lr, "weight_decay": 0.0},
            {"params": list(self.head.parameters()), "lr": hp.lr, "weight_decay": hp.lam * hp.weight_decay}])

    def predict_groups(self, index: Tensor) -> Tensor:
        """Age-group index (0–3, conventions: Faces and age) of subjects ``index``."""
        with torch.no_grad():
            logp, _ = self.age_outputs(self(index))
        return logp.argmax(-1)


def _measurements(tensors: dict[str, Tensor]) -> Measurements:
    return Measurements(tensors["theta_i"], tensors["theta_s"], tensors["phi_s"], tensors["radiance"],
                        tensors["weight"])


def read_checkpoint(path, name: str = "checkpoint") -> dict:
    """The checkpoint a :class:`JointAgeModule` was trained into, loaded weights-only (a pickle that
    would build other Python objects, and run their code, is refused), on the CPU.

    Raises:
        FileNotFoundError: no file at ``path`` (or a folder).
        InputError: naming ``name`` and ``path``: an empty file, a file that is no torch file (text,
            an image), a truncated one, a pickle of other objects, or a torch file without the keys
            of a ``torchskin train`` checkpoint (:data:`CHECKPOINT_KEYS`; a plain state dict has none).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{name}: {path}: " + ("is a folder, not a checkpoint file" if path.is_dir()
                                                     else "no such checkpoint file"))
    raw = path.read_bytes()
    if not raw:
        raise InputError(f"{name}: {path}: an empty file, not a checkpoint")
    if not raw.startswith((b"PK\x03\x04", b"\x80")):       # torch's zip format, or a bare pickle
        raise InputError(f"{name}: {path}: not a torch checkpoint (it starts with {raw[:8]!r}); expected a "
                         "checkpoint file torchskin train wrote")
    try:
        checkpoint = torch.load(io.BytesIO(raw), map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        if "Weights only load failed" not in str(exc):
            raise InputError(f"{name}: {path}: a damaged torch file ({' '.join(str(exc).split())[:120]})") from None
        raise InputError(f"{name}: {path}: refused: it holds Python objects other than tensors and plain values, "
                         "which a weights-only load does not build (their code could run); not a checkpoint of "
                         "torchskin train") from None
    except (RuntimeError, EOFError, KeyError, ValueError, OSError):
        raise InputError(f"{name}: {path}: a truncated or damaged torch file ({len(raw)} bytes); expected a "
                         "complete checkpoint file torchskin train wrote") from None
    missing = [k for k in CHECKPOINT_KEYS if not isinstance(checkpoint, dict) or k not in checkpoint]
    if missing:
        held = f"a {type(checkpoint).__name__}" if not isinstance(checkpoint, dict) else \
            f"keys {sorted(map(str, checkpoint))[:5]}"
        raise InputError(f"{name}: {path}: a torch file holding {held}, not a checkpoint of torchskin train "
                         f"(missing {', '.join(missing)}; a plain state dict is not enough)")
    return checkpoint
