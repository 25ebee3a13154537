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

import dataclasses
from typing import Sequence

import pytorch_lightning as pl
import torch
from torch import Tensor, nn

from ..errors import ConfigError
from ..fitting import fit
from ..fitting.losses import CurveLoss, normalize, normalize_data
from ..fitting.metrics import delta_rms
from ..models.registry import build_model
from ..faces.age_groups import AGE_GROUPS
from .anchor import (chi2_rise, curve_sse, error_variance, fit_anchor, mahalanobis, noise_variance, sse_ratio,
                     undetermined)
from .checkpoint import LAYOUT_KEY
from .heads import HEADS, build_head, ordinal_to_log_probs
from .physics_fits import curves_with_data, fit_options, measurements
from .population import PopulationHead
from .metrics import stage_metrics
from .options import HeadOptions, JointOptions, as_options
from .epoch_hooks import EpochHooks
from .selection import SELECTION_KEY, EpochSelection
from .splits import age_group_index
from .subject_statistics import feature_statistics, label_statistics
from .two_stage import solve_head

STAGES = ("val", "test")


class JointAgeModule(EpochHooks, pl.LightningModule):
    """Joint physics + age model on a :class:`~torchskin.training.FaceCurvesDataModule`.

    The physics and the head are built in :meth:`configure_model` from the trainer's data
    module (physics fitted to every subject's curves, head initialized, features standardized
    over the training subjects), or from a checkpoint's layout by :meth:`load_from_checkpoint`.

    Args:
        model: registry name of the scattering model (default the absorptive Exponential).
        features: physics parameters the head sees (standardized over the training subjects).
        head: ``"linear"``, ``"mlp"`` (one hidden layer), ``"ordinal"`` or ``"population"`` (a class-conditional
            Gaussian over all of a subject's parameters with a subject effect and the fit's errors,
            :class:`~torchskin.training.population.PopulationHead`, solved by maximum likelihood).
        lam: λ, the weight of the age loss (and of the anchor) beside the rendering loss (whose scale
            is the squared normalized residual, ~1e-4 per curve for skin).
        normalization: of the rendering loss and the physics fits (``"scale"``, conventions: Faces and age).
        bounds: fit ranges of the physics fits (default the model's study ranges, :func:`~torchskin.models.study_policy`;
            conventions: Faces and age); fixed: values held fixed (default its held study values: n = 1.37 in the layered
            models, which the flash curves barely constrain).
        fit_method: method of the physics fits (the initial one and that of predicted subjects).
        head_options: the head's size, age loss, learning rate, weight decay and class weights
            (:class:`~torchskin.training.options.HeadOptions`).
        joint: where training starts (by default the two-stage answer: the fit, and the head at its
            optimum on the fitted features), the physics' learning rate, the Mahalanobis anchor to the
            fit and the epoch selection on the validation subjects
            (:class:`~torchskin.training.options.JointOptions`).

    Loss of a batch of training subjects = rendering loss + λ · (age loss + ``anchor`` · ½ Σ ((p − p̂)/σ̂)²
    + ``fidelity`` · ½ Δχ²), p̂ and σ̂ the fit's values and standard errors, Δχ² the curves' χ² rise over
    the fit's noise (:mod:`~torchskin.training.anchor`). Starting from the two-stage answer, the head is
    not stepped by Adam: it is solved again (:func:`~torchskin.training.two_stage.solve_head`) on the
    training subjects' physics after every epoch, so that the joint objective is minimised by block
    coordinate descent and a physics that does not move leaves the two-stage head. With ``select``,
    the state of the epoch with the lowest validation age loss is kept at the end of ``fit``
    (epoch 0, the start, included: ties keep the earlier); ``selected_epoch`` says which.

    Attributes:
        layout: ``{"subjects": S, "regions": [...], "channels": [...]}`` once built (None before).
        has_curve: ``(S, R, C)`` bool buffer once built: the subjects' curves with data to fit; the
            features of the others are masked in the head.
        anchor_value, anchor_weight: ``(S, R, C, P)`` buffers, the fit's p̂ and 1/σ̂ of the
            :meth:`anchor_names` parameters (weight 0 where the fit left one undetermined: held there).
        fit_sse, noise_var: ``(S, R, C)`` and ``(R, C)`` buffers, the fit's residual sum of squares per
            curve and the noise variance pooled over the subjects; ``train_render_rms_ratio`` (logged per
            epoch: the mean over the training subjects of :meth:`render_rms_ratio`) is their render RMS over
            the fit's.
    """

    def __init__(self, model: str = "absorptive-exponential", features: list[str] = ("slope", "beta", "absorption"),
                 head: str = "linear", lam: float = 1e-3, normalization: str = "scale", bounds: dict | None = None,
                 fixed: dict | None = None, fit_method: str = "gradient", head_options: HeadOptions = HeadOptions(),
                 joint: JointOptions = JointOptions()):
        super().__init__()
        self.head_options = as_options(HeadOptions, head_options, "head_options")
        self.joint = as_options(JointOptions, joint, "joint")
        if head not in HEADS:
            raise ConfigError(f"head: expected one of {HEADS}, got {head!r}")
        if lam < 0:
            raise ConfigError(f"lam: expected λ ≥ 0, got {lam}")
        if head in ("ordinal", "population") and self.head_options.age_loss != "ce":
            raise ConfigError(f"head {head!r} predicts age groups: use head_options.age_loss 'ce'")
        if head == "population" and self.joint.start != "two-stage":
            raise ConfigError(f"joint.start: the population head is solved by maximum likelihood on the fitted "
                              f"physics and their errors, so it starts from the two-stage answer; got "
                              f"{self.joint.start!r}")
        # plain values, so that a weights-only load of the checkpoint reads them
        self.save_hyperparameters({"model": model, "features": list(features), "head": head, "lam": lam,
                                   "normalization": normalization, "bounds": bounds, "fixed": fixed,
                                   "fit_method": fit_method, "head_options": dataclasses.asdict(self.head_options),
                                   "joint": dataclasses.asdict(self.joint)})
        self.features = tuple(features)
        probe = build_model(model)
        unknown = [f for f in self.features if f not in probe.parameter_names()]
        if unknown:
            raise ConfigError(f"features: {unknown} are not parameters of {model} ({probe.parameter_names()})")
        fixed = self.fit_settings()["fixed"]
        self._anchored = tuple(n for n in probe.free_names() if n not in fixed)
        self.render_loss = CurveLoss(normalization)
        self.physics: nn.Module | None = None
        self.head: nn.Module | None = None
        self.layout: dict | None = None
        self.selection = EpochSelection()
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
        return fit_options(hp.model, hp.normalization, hp.fit_method, hp.bounds, hp.fixed)

    def fit_result(self, tensors: dict[str, Tensor]):
        """The :class:`~torchskin.fitting.result.FitResult` of curves ``tensors`` (radiance, angles, weight
        ``(B, R, C, K)``) fitted with :meth:`fit_settings`: values, standard errors, RMS; curves without
        data (:meth:`curves_with_data`) hold the model's defaults."""
        return fit(self.hparams.model, measurements(tensors), **self.fit_settings())

    def curves_with_data(self, tensors: dict[str, Tensor]) -> Tensor:
        """``(B, R, C)`` bool: the curves of ``tensors`` that carry the points a fit with
        :meth:`fit_settings` needs (the fit's own rule, :func:`~torchskin.fitting.coverage.no_signal`)."""
        return curves_with_data(self.hparams.model, tensors, self.fit_settings())

    def feature_mask(self, has_curve: Tensor) -> Tensor:
        """``(B, R·C·F)`` bool, the features that come from a fitted curve, from ``has_curve (B, R, C)``."""
        return has_curve.unsqueeze(-1).expand(*has_curve.shape, len(self.features)).flatten(1)

    def anchor_names(self) -> list[str]:
        """The physics parameters the training subjects learn (and the anchor holds): the free ones not fixed."""
        return list(self._anchored)

    def build(self, tensors: dict[str, Tensor], train_index: Tensor, regions: Sequence[str],
              channels: Sequence[str], init_fit: bool | None = None) -> None:
        """Create the physics (fitted to every subject's curves), the anchor, the feature normalization
        and the head (at its two-stage optimum with the ``"two-stage"`` start).

        Args:
            tensors: a data module's ``tensors`` (curves ``(S, R, C, K)``, ``age``, ``group``).
            train_index: the training subjects (their physics learn; the others' stay frozen).
            regions, channels: the names of the curves' R regions and C channels.
            init_fit: fit the physics first (default: unless ``joint.start`` is ``"defaults"``); False
                leaves every value to a state dict loaded next (resuming).
        """
        S = tensors["radiance"].shape[0]
        held_out = torch.ones(S, dtype=torch.bool)
        held_out[train_index] = False
        result = self.fit_result(tensors) if (self.joint.start != "defaults" if init_fit is None else init_fit) \
            else None
        layout = {"subjects": S, "regions": list(regions), "channels": list(channels)}
        self._assemble(layout, held_out, None if result is None else result.model)
        if result is not None:
            self._anchor(result, held_out)
        self.has_curve.copy_(self.curves_with_data(tensors))
        train_index = torch.as_tensor(train_index)
        self._standardize(train_index)
        self._label_statistics(tensors["age"][train_index], tensors["group"][train_index])
        if result is not None and self.joint.start == "two-stage":
            self.solve_head(train_index, tensors["group"][train_index], tensors["age"][train_index])

    def _anchor(self, result, held_out: Tensor) -> None:
        """The anchor buffers from fit ``result``; training subjects' parameters it leaves undetermined frozen."""
        values, weights, sse = fit_anchor(result, self.anchor_names())
        self.anchor_value.copy_(values)
        self.anchor_weight.copy_(weights)
        self.fit_sse.copy_(sse)
        self.noise_var.copy_(noise_variance(sse, result.num_points, len(self.anchor_names())))
        hold = undetermined(weights) & ~held_out.view(-1, 1, 1, 1)
        for j, name in enumerate(self.anchor_names()):
            self.physics.freeze(name, hold[..., j])

    def _standardize(self, train_index: Tensor) -> None:
        with torch.no_grad():
            f = self.raw_features(train_index)
        present = self.feature_mask(self.has_curve[train_index]).to(f.dtype)
        # the population head's subject effect and age shifts are shared by the curves in the parameter's
        # own units, which a scale per curve would distort: one scale per parameter for it
        pooled = len(self.features) if self.hparams.head == "population" else None
        for buffer, value in zip((self.feature_mean, self.feature_std), feature_statistics(f, present, pooled)):
            buffer.copy_(value)

    def _label_statistics(self, ages: Tensor, groups: Tensor) -> None:
        group_ages, weights = label_statistics(ages, groups)
        self.group_ages.copy_(group_ages)
        if self.head_options.balanced:
            self.class_weight.copy_(weights)
        self.age_mean.copy_(ages.mean())
        self.age_std.copy_(ages.std().clamp_min(1.0))

    def solve_head(self, index: Tensor, group: Tensor, age: Tensor) -> float:
        """Set the head to its optimum on the current physics of subjects ``index`` (their ``group`` and
        ``age``): minimum of age loss + ``weight_decay``/2 · ‖head‖², ‖·‖ of the ``mlp`` head's output layer
        alone (:func:`~torchskin.training.two_stage.solve_head`)."""
        with torch.no_grad():
            f = self.raw_features(index)
        has = self.has_curve[index]
        if isinstance(self.head, PopulationHead):
            z, variance = self.standardized(f, has, self.stored_variance(index))
            return self.head.solve(z, variance, group.to(f.device))
        labels = {"group": group.to(f.device), "age": age.to(f.device)}
        # the mlp's output layer alone is penalized: with every layer held at this strength the
        # optimum of a tanh network is its zero point, one output for every subject
        decayed = list(self.head[-1].parameters()) if isinstance(self.head, nn.Sequential) else None
        return solve_head(self.head, lambda: self.age_loss_of(self.head_outputs(f, has), labels),
                          self.head_options.weight_decay, decayed=decayed)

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
        P = len(self.anchor_names())
        for name, value in (("feature_mean", torch.zeros(F)), ("feature_std", torch.ones(F)),
                            ("group_ages", torch.zeros(groups)), ("class_weight", torch.ones(groups)),
                            ("age_mean", torch.tensor(0.0)), ("age_std", torch.tensor(1.0)),
                            ("anchor_value", torch.zeros(S, R, C, P)), ("anchor_weight", torch.zeros(S, R, C, P)),
                            ("fit_sse", torch.zeros(S, R, C)), ("noise_var", torch.ones(R, C))):
            self.register_buffer(name, value.to(torch.float64))
        self.register_buffer("has_curve", torch.ones(S, R, C, dtype=torch.bool))
        ho = self.head_options
        self.head = build_head(hp.head, F, groups if ho.age_loss == "ce" else 1, ho.hidden, dtype=torch.float64,
                               per_curve=len(self.features))

    def on_save_checkpoint(self, checkpoint: dict) -> None:
        checkpoint[LAYOUT_KEY] = dict(self.layout)
        checkpoint[SELECTION_KEY] = self.selection.state_dict()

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
        if checkpoint.get(SELECTION_KEY) is not None:
            self.selection.load_state_dict(checkpoint[SELECTION_KEY])

    # ---- the forward pieces -----------------------------------------------------------------------
    def features_of(self, params: dict[str, Tensor]) -> Tensor:
        """``(B, R·C·F)`` features from physical parameters ``(B, R, C)``, F = ``features``, not standardized."""
        return torch.stack([params[n] for n in self.features], -1).flatten(1)

    def raw_features(self, index: Tensor) -> Tensor:
        """The physics parameters the head sees, not yet standardized: ``(len(index), R·C·F)`` for
        subjects ``index``, F = ``features``."""
        return self.features_of(self.physics.physical(index))

    def standardized(self, features: Tensor, has_curve: Tensor, variance: Tensor | None = None):
        """Raw features ``(B, R·C·F)`` standardized with the training subjects' statistics, those of curves
        without data (``has_curve (B, R, C)`` False) 0; with the fits' ``variance`` of them ``(B, R·C·F)``,
        also that variance in standardized units (infinite where there is no curve)."""
        z = (features - self.feature_mean) / self.feature_std
        mask = self.feature_mask(has_curve)
        z = torch.where(mask, z, torch.zeros_like(z))
        if variance is None:
            return z
        return z, torch.where(mask, variance / self.feature_std ** 2, torch.full_like(variance, torch.inf))

    def stored_variance(self, index: Tensor) -> Tensor | None:
        """``(B, R·C·F)``: the fit's error variance σ̂² of the features of subjects ``index``
        (:func:`~torchskin.training.anchor.error_variance` of their anchor weights); None for a head that
        does not read it (all but the population head)."""
        if not isinstance(self.head, PopulationHead):
            return None
        return error_variance(self.anchor_weight[index], self.anchor_names(), self.features)

    def head_outputs(self, features: Tensor, has_curve: Tensor, variance: Tensor | None = None) -> Tensor:
        """Head outputs from raw features ``(B, R·C·F)`` (:meth:`standardized`); the population head also
        reads the fits' ``variance`` of them (:meth:`stored_variance`), which the others ignore."""
        if isinstance(self.head, PopulationHead):
            if variance is None:
                raise ValueError("variance: the population head needs the fits' error variance of the features")
            return self.head(*self.standardized(features, has_curve, variance))
        return self.head(self.standardized(features, has_curve))

    def forward(self, index: Tensor) -> Tensor:
        """Head outputs for subjects ``index``: group logits (``ce``; the population head's class
        log-likelihoods), cumulative logits (ordinal) or age (``mse``)."""
        return self.head_outputs(self.raw_features(index), self.has_curve[index], self.stored_variance(index))

    def age_outputs(self, out: Tensor) -> tuple[Tensor, Tensor]:
        """(group log-probabilities, predicted age) from head outputs; a regressing head's
        log-probabilities are those of its age's group (0 and −inf)."""
        hp = self.hparams
        if self.head_options.age_loss == "mse":
            age = out[:, 0] * self.age_std + self.age_mean
            groups = age_group_index(age.detach())
            return nn.functional.one_hot(groups, len(AGE_GROUPS)).to(age.dtype).log(), age
        logp = ordinal_to_log_probs(out) if hp.head == "ordinal" else torch.log_softmax(out, -1)
        return logp, logp.exp() @ self.group_ages

    def _render(self, batch) -> tuple[Tensor, Tensor]:
        pred = self.physics(batch["theta_i"], batch["theta_s"], batch["phi_s"], index=batch["index"])
        valid = batch["weight"] > 0
        return pred, self.render_loss(pred, batch["radiance"], valid, batch["weight"])

    def age_loss_of(self, out: Tensor, batch) -> Tensor:
        """The age loss of head outputs ``out`` ``(B, outputs)`` against a batch's labels (its ``group`` for
        ``ce``, its ``age`` in years for ``mse``): what training, the head's solve and the epoch selection minimize."""
        if self.head_options.age_loss == "mse":
            return nn.functional.mse_loss(out[:, 0], (batch["age"] - self.age_mean) / self.age_std)
        logp, _ = self.age_outputs(out)
        return nn.functional.nll_loss(logp, batch["group"], weight=self.class_weight, reduction="none").mean()

    # ---- Lightning hooks ----------------------------------------------------------------------------
    def training_step(self, batch, batch_idx):
        index = batch["index"]
        pred, render = self._render(batch)
        params = self.physics.physical(index)
        age = self.age_loss_of(self.head_outputs(self.features_of(params), self.has_curve[index],
                                                 self.stored_variance(index)), batch)
        names = self.anchor_names()
        anchor = mahalanobis(params, names, self.anchor_value[index], self.anchor_weight[index]).mean()
        sse = curve_sse(pred, batch["radiance"], batch["weight"], self.hparams.normalization)
        rise = chi2_rise(sse, self.fit_sse[index], self.noise_var).mean()
        loss = render + self.hparams.lam * (age + self.joint.anchor * anchor + self.joint.fidelity * rise)
        self.log_dict({"train_render_loss": render, "train_age_loss": age, "train_anchor": anchor,
                       "train_chi2_rise": rise, "train_loss": loss},
                      on_step=False, on_epoch=True, batch_size=index.numel(), sync_dist=True)
        per_subject = torch.stack([sse_ratio(a, b) for a, b in zip(sse.detach(), self.fit_sse[index])])
        self.log("train_render_rms_ratio", per_subject.mean(), on_step=False, on_epoch=True,
                 batch_size=index.numel(), sync_dist=True)
        return loss

    def render_rms_ratio(self, tensors: dict[str, Tensor], index: Tensor) -> float:
        """The render RMS of subjects ``index`` (curves ``tensors`` of every subject) over their fit's,
        pooled over their fitted curves (:func:`~torchskin.training.anchor.sse_ratio`; 1 at the fit)."""
        t = {k: tensors[k][index] for k in ("theta_i", "theta_s", "phi_s", "radiance", "weight")}
        with torch.no_grad():
            pred = self.physics(t["theta_i"], t["theta_s"], t["phi_s"], index=index)
            sse = curve_sse(pred, t["radiance"], t["weight"], self.hparams.normalization)
        return float(sse_ratio(sse, self.fit_sse[index]))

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
            result = self.fit_result(curves)
            has_curve = self.curves_with_data(curves)
            variance = None
            if isinstance(self.head, PopulationHead):
                weights = fit_anchor(result, self.anchor_names())[1].to(self.feature_mean)
                variance = error_variance(weights, self.anchor_names(), self.features)
            logp, age = self.age_outputs(self.head_outputs(self.features_of(result.model.physical()), has_curve,
                                                           variance))
        return {"index": batch["index"], "group": logp.argmax(-1), "probabilities": logp.exp(), "age": age,
                "missing": ~has_curve}

    def configure_optimizers(self):
        groups = [{"params": list(self.physics.parameters()), "lr": self.joint.physics_lr, "weight_decay": 0.0}]
        if self.joint.start != "two-stage":     # else the head is solved after every epoch
            ho = self.head_options
            groups.append({"params": list(self.head.parameters()), "lr": ho.lr,
                           "weight_decay": self.hparams.lam * ho.weight_decay})
        return torch.optim.Adam(groups)

    def predict_groups(self, index: Tensor) -> Tensor:
        """Age-group index (0–3, conventions: Faces and age) of subjects ``index``."""
        with torch.no_grad():
            logp, _ = self.age_outputs(self(index))
        return logp.argmax(-1)
