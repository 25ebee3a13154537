"""``FaceCurvesDataModule``: the face study's curves per subject, split and batched for Lightning."""
from __future__ import annotations

import dataclasses
from pathlib import Path

import pytorch_lightning as pl
import torch
from torch import Tensor
from torch.utils.data import DataLoader, Dataset

from ..errors import ConfigError
from ..faces import extract_curves, load_dataset
from .checks import check_data_paths
from .cohorts import cohort_folder, ensure_cohort
from .options import LoadingOptions, as_options
from .splits import age_group_index, check_fractions, stratified_split


class SubjectCurves(Dataset):
    """One item per subject: its index in the cohort, curves ``(R, C, K)``, angles, weight, age, group."""

    def __init__(self, tensors: dict[str, Tensor], index: Tensor):
        self.tensors, self.index = tensors, index

    def __len__(self) -> int:
        return int(self.index.numel())

    def __getitem__(self, i: int) -> dict[str, Tensor]:
        s = int(self.index[i])
        return {"index": torch.tensor(s), **{k: v[s] for k, v in self.tensors.items()}}


class FaceCurvesDataModule(pl.LightningDataModule):
    """Curves per subject × region × channel from a capture dataset or the synthetic cohort.

    Args:
        dataset: a capture dataset folder (:func:`torchskin.faces.load_dataset`'s format); None uses
            the synthetic cohort of the settings below, in its own folder under ``cohort_dir``
            (:func:`~torchskin.training.cohorts.cohort_folder`): rendered by :meth:`prepare_data`
            when missing, then reused; a folder recording other settings is refused.
        subjects, age_effect, size: the synthetic cohort's settings (and ``loading.cohort_seed``)
            (:func:`torchskin.faces.synthetic_cohort`; ``age_effect`` 0 is a null cohort).
        regions, channels: names to keep (default all).
        fractions: train / val / test shares, stratified by the study's age group, per subject; training,
            validating and testing need at least one subject on each side.
        batch_size: subjects per batch (per rank under DDP).
        loading: :class:`~torchskin.training.options.LoadingOptions`: ``seed``, of the split and of the
            batch order (one process shuffles with a generator of this seed whose state travels in
            checkpoints, so a resumed run sees the batches an uninterrupted one would; under DDP
            Lightning's ``use_distributed_sampler`` gives each rank its share of the training subjects,
            shuffled by the seed of ``seed_everything``), ``cohort_seed``, the synthetic cohort's, and
            ``num_workers``, the DataLoader's.

    After :meth:`setup`: ``tensors`` (radiance, theta_i, theta_s, phi_s, weight, age, group
    over all subjects), ``train_index``/``val_index``/``test_index``, ``regions``, ``channels``,
    ``subjects``. The predict loader holds every subject.
    """

    def __init__(self, dataset: str | None = None, cohort_dir: str = "out/cohort", subjects: int = 48,
                 age_effect: float = 0.02, size: int = 64, regions: list[str] | None = None,
                 channels: list[str] | None = None, fractions: tuple[float, float, float] = (0.6, 0.2, 0.2),
                 batch_size: int = 16, loading: LoadingOptions = LoadingOptions()):
        super().__init__()
        self.loading = as_options(LoadingOptions, loading, "loading")
        # plain values, as a checkpoint records them
        self.save_hyperparameters({"dataset": dataset, "cohort_dir": cohort_dir, "subjects": subjects,
                                   "age_effect": age_effect, "size": size, "regions": regions, "channels": channels,
                                   "fractions": fractions, "batch_size": batch_size,
                                   "loading": dataclasses.asdict(self.loading)})
        if batch_size < 1:
            raise ConfigError(f"batch_size: expected at least 1, got {batch_size}")
        check_fractions(fractions)
        if dataset is None:
            cohort_folder(cohort_dir, subjects, age_effect, size, self.loading.cohort_seed)  # the settings, checked now
        check_data_paths(dataset, cohort_dir)
        self.tensors: dict[str, Tensor] | None = None
        self.generator = torch.Generator().manual_seed(self.loading.seed)

    @property
    def data_path(self) -> Path:
        """The dataset read: ``dataset``, or the synthetic cohort's folder."""
        hp = self.hparams
        if hp.dataset is not None:
            return Path(hp.dataset)
        return cohort_folder(hp.cohort_dir, hp.subjects, hp.age_effect, hp.size, self.loading.cohort_seed)

    def prepare_data(self) -> None:
        """Render the synthetic cohort when its folder has none (once, on one process per node)."""
        hp = self.hparams
        if hp.dataset is None:
            ensure_cohort(hp.cohort_dir, hp.subjects, hp.age_effect, hp.size, self.loading.cohort_seed)

    def setup(self, stage: str | None = None) -> None:
        """Load the curves (rendering is :meth:`prepare_data`'s); check the split unless predicting."""
        if self.tensors is None:
            hp = self.hparams
            if hp.dataset is None:
                ensure_cohort(hp.cohort_dir, hp.subjects, hp.age_effect, hp.size, self.loading.cohort_seed,
                              render=False)
            self.load_curves(extract_curves(load_dataset(self.data_path), progress=False))
        if stage != "predict":
            self.check_split()

    def check_split(self) -> None:
        """Refuse a split with no training, validation or test subject.

        Raises:
            ValueError: naming the empty sides, the subject count and ``fractions``.
        """
        sides = {"training": self.train_index, "validation": self.val_index, "test": self.test_index}
        empty = [name for name, index in sides.items() if index.numel() == 0]
        if empty:
            counts = ", ".join(f"{index.numel()} {name}" for name, index in sides.items())
            raise ConfigError(f"fractions: {len(self.subjects)} subjects split by age group into {counts} subjects "
                             f"(fractions {tuple(self.hparams.fractions)}); {' and '.join(empty)} need at least one: "
                             f"use more subjects or other fractions")

    def load_curves(self, curves) -> None:
        """Use a :class:`~torchskin.faces.FaceCurves` (instead of reading ``dataset``)."""
        hp = self.hparams
        r_idx = _pick(curves.regions, hp.regions, "regions")
        c_idx = _pick(curves.channels, hp.channels, "channels")
        m = curves.measurements
        K = m.num_angles

        def take(t: Tensor) -> Tensor:
            t = torch.broadcast_to(t, m.radiance.shape)
            return t[:, r_idx][:, :, c_idx].to(torch.float64).contiguous()

        shape = m.radiance.shape
        weight = m.weight if m.weight is not None else torch.ones(shape, dtype=m.radiance.dtype)
        valid = m.valid
        ages = curves.ages.to(torch.float64).clone()
        self.tensors = {
            "radiance": take(torch.where(valid, m.radiance, torch.zeros_like(m.radiance))),
            "weight": take(torch.where(valid, weight, torch.zeros_like(weight))),
            "theta_i": take(m.theta_i), "theta_s": take(m.theta_s), "phi_s": take(m.phi_s),
            "age": ages, "group": age_group_index(ages),
        }
        self.regions = tuple(curves.regions[i] for i in r_idx)
        self.channels = tuple(curves.channels[i] for i in c_idx)
        self.subjects = tuple(curves.subjects)
        self.num_angles = K
        self.train_index, self.val_index, self.test_index = stratified_split(ages, hp.fractions, self.loading.seed)

    def _loader(self, index: Tensor, shuffle: bool) -> DataLoader:
        workers = self.loading.num_workers
        return DataLoader(SubjectCurves(self.tensors, index), batch_size=self.hparams.batch_size, shuffle=shuffle,
                          generator=self.generator if shuffle else None, num_workers=workers,
                          persistent_workers=workers > 0)

    def train_dataloader(self) -> DataLoader:
        return self._loader(self.train_index, True)

    def val_dataloader(self) -> DataLoader:
        return self._loader(self.val_index, False)

    def test_dataloader(self) -> DataLoader:
        return self._loader(self.test_index, False)

    def predict_dataloader(self) -> DataLoader:
        return self._loader(torch.arange(len(self.subjects)), False)

    def state_dict(self) -> dict:
        """The batch-order generator's state (saved in checkpoints, so that resuming is exact)."""
        return {"generator": self.generator.get_state()}

    def load_state_dict(self, state_dict: dict) -> None:
        self.generator.set_state(state_dict["generator"])

    # torch.multiprocessing (ddp_spawn) sends tensors through shared memory, which a temporary (as
    # the state a torch.Generator pickles) does not outlive: the generator's state travels as bytes
    def __getstate__(self) -> dict:
        return {**self.__dict__, "generator": self.generator.get_state().numpy().tobytes()}

    def __setstate__(self, state: dict) -> None:
        generator = torch.Generator()
        generator.set_state(torch.frombuffer(bytearray(state["generator"]), dtype=torch.uint8))
        self.__dict__.update(state, generator=generator)


def _pick(names: tuple[str, ...], wanted, what: str) -> list[int]:
    if wanted is None:
        return list(range(len(names)))
    missing = [w for w in wanted if w not in names]
    if missing:
        raise ConfigError(f"{what}: {missing} not in the curves' {what} {list(names)}")
    return [names.index(w) for w in wanted]
