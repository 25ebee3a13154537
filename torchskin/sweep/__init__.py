"""Config sweeps: a grid over config keys, one atomically written result per trial, resumable, local or Ray."""
from .grid import Trial, expand_grid, trial_id
from .runner import BACKENDS, SweepConfig, run_sweep
from .store import write_tables
from .trials import TRIALS, fit_recovery, run_trial

__all__ = ["SweepConfig", "run_sweep", "expand_grid", "Trial", "trial_id", "write_tables", "TRIALS",
           "run_trial", "fit_recovery", "BACKENDS"]
