"""The joint module's hooks around its epochs: the two-stage head solved again after every epoch, and
the epoch selection on the validation subjects (:class:`~torchskin.training.selection.EpochSelection`).

A mixin of :class:`~torchskin.training.JointAgeModule` (it uses the module's ``joint`` options,
``selection``, :meth:`~torchskin.training.JointAgeModule.solve_head` and age loss, and the trainer's
data module).
"""
from __future__ import annotations

import torch
from pytorch_lightning.trainer.states import TrainerFn

from ..errors import ConfigError


class EpochHooks:
    """Lightning hooks: the two-stage head after each training epoch; the selection of the epoch kept."""

    def on_train_batch_end(self, outputs, batch, batch_idx) -> None:
        if self.joint.start == "two-stage" and batch_idx + 1 == self.trainer.num_training_batches:
            dm = self.trainer.datamodule
            self.solve_head(dm.train_index.to(self.device), dm.tensors["group"][dm.train_index],
                            dm.tensors["age"][dm.train_index])

    def validation_score(self) -> float:
        """The age loss of the data module's validation subjects (their physics is the fit's), the
        epoch selection's score."""
        dm = self.trainer.datamodule
        index = dm.val_index
        labels = {"group": dm.tensors["group"][index].to(self.device), "age": dm.tensors["age"][index].to(self.device)}
        with torch.no_grad():
            return float(self.age_loss_of(self(index.to(self.device)), labels))

    def on_train_start(self) -> None:
        if self.joint.select and self.selection.epoch is None:      # a resumed run has its record already
            if not self.trainer.limit_val_batches or self.trainer.check_val_every_n_epoch is None:
                raise ConfigError("joint.select: the epoch is selected on the validation subjects, but the trainer "
                                  "validates none (limit_val_batches 0): validate, or set joint.select false")
            self.selection.offer(0, self.validation_score(), self)

    def on_validation_epoch_end(self) -> None:
        if self.joint.select and not self.trainer.sanity_checking and self.trainer.state.fn == TrainerFn.FITTING:
            self.selection.offer(self.current_epoch + 1, self.validation_score(), self)

    def on_fit_end(self) -> None:
        self.use_selected()

    def on_test_start(self) -> None:
        self.use_selected()

    def on_predict_start(self) -> None:
        self.use_selected()

    def use_selected(self) -> None:
        """Load the selected epoch's state (a checkpoint holds the last epoch's, and the selection)."""
        if self.joint.select:
            self.selection.restore(self)

    @property
    def selected_epoch(self) -> int | None:
        """The epoch whose state ``fit`` kept (0: the start), None without selection."""
        return self.selection.epoch if self.joint.select else None
