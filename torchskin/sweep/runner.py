"""Run a sweep: every trial of the grid, skipping those already finished, locally or on Ray.

Resumable by construction: a trial's result is written in one atomic rename when it
finishes, and a (re)started sweep runs only the trials without a result — so a
sweep killed at any moment (SIGKILL included) and started again loses at most the
trials that were running, and never redoes a finished one.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

from ..config import check_keys, load_config, resolve_path
from ..io import check_output_dir
from ..errors import ConfigError
from .grid import Trial, expand_grid
from .store import is_done, load_result, save_result, write_tables
from .trials import CHECKS, TRIALS, run_trial

BACKENDS = ("local", "ray")


@dataclass
class SweepConfig:
    """``trial`` kind, the ``base`` config of every trial, the ``grid`` over its keys, the ``out`` folder."""

    trial: str
    base: dict
    grid: dict
    out: Path
    ray: dict = field(default_factory=dict)

    @classmethod
    def from_yaml(cls, path, out=None) -> "SweepConfig":
        """Read a sweep config; ``base`` may be a mapping or a path to a YAML file (relative paths
        against the config's folder, as ``out``; a ``joint`` base's own paths against the folder
        of the file that holds them)."""
        path = Path(path)
        raw = load_config(path)
        check_keys(str(path), raw, ("trial", "base", "grid", "out", "ray"))
        for key in ("trial", "grid"):
            if key not in raw:
                raise ConfigError(f"{path}: missing key {key!r}")
        if raw["trial"] not in TRIALS:
            raise ConfigError(f"{path}: trial: expected one of {sorted(TRIALS)}, got {raw['trial']!r}")
        base, base_dir = raw.get("base") or {}, path.parent
        if isinstance(base, str):
            base_file = resolve_path(base, path.parent)
            base, base_dir = load_config(base_file), base_file.parent
        if not isinstance(base, dict):
            raise ConfigError(f"{path}: base: expected a mapping or a YAML file name")
        if raw["trial"] == "joint":
            from ..training.run import resolve_config_paths

            # as `torchskin train` reads it: relative paths against the folder of the file that holds them
            base = resolve_config_paths(base, base_dir)
        target = out if out is not None else raw.get("out", "sweep_out")
        return cls(raw["trial"], base, raw["grid"], resolve_path(target, path.parent if out is None else "."),
                   dict(raw.get("ray") or {}))

    def trials(self) -> list[Trial]:
        return expand_grid(self.base, self.grid)


def run_local(cfg: SweepConfig, todo: list[Trial], bar) -> None:
    for trial in todo:
        bar.set_postfix_str(trial.id[:40])
        t = time.perf_counter()
        metrics = run_trial(cfg.trial, trial.config)
        save_result(cfg.out, trial, metrics, time.perf_counter() - t)
        bar.update(1)


def run_sweep(cfg: SweepConfig, backend: str = "local", *, progress: bool = False, ray_address: str | None = None,
              num_cpus: int | None = None) -> list[dict]:
    """Run the trials not finished yet; returns every finished trial's record (grid order).

    ``results.csv`` and ``results.md`` in ``cfg.out`` are rewritten at the end (and
    hold every finished trial, those of earlier runs included).
    """
    from tqdm.auto import tqdm

    if backend not in BACKENDS:
        raise ValueError(f"backend: expected one of {BACKENDS}, got {backend!r}")
    trials = cfg.trials()
    check = CHECKS.get(cfg.trial)
    for t in trials if check else ():
        try:
            check(t.config)
        except (ValueError, TypeError, KeyError) as exc:
            raise ConfigError(f"trial {t.id}: {exc}") from None
    address = ray_address or cfg.ray.get("address")
    if backend == "ray":
        from .ray_backend import check_reachable

        check_reachable(address)
    check_output_dir(cfg.out)
    todo = [t for t in trials if not is_done(cfg.out, t)]
    with tqdm(total=len(trials), initial=len(trials) - len(todo), disable=not progress, desc="sweep",
              unit="trial") as bar:
        try:
            if backend == "local":
                run_local(cfg, todo, bar)
            else:
                from .ray_backend import run_on_ray

                run_on_ray(cfg, todo, bar, address=address,
                           num_cpus=num_cpus or cfg.ray.get("num_cpus"))
        finally:
            records = [load_result(cfg.out, t) for t in trials if is_done(cfg.out, t)]
            if records:
                write_tables(cfg.out, records)
    return records
