"""Every value of an age-study or sweep config checked before any work: one line naming the key."""
import pytest

from torchskin.sweep import expand_grid


def test_grid_trials_own_their_values():
    grid = {"bounds": [{"slope": [0.1, 1.0]}], "bounds.beta": [[0.1, 0.5], [0.2, 0.9]]}
    trials = expand_grid({"model": "rh-exponential"}, grid)
    betas = [t.config["bounds"]["beta"] for t in trials]
    assert betas == [[0.1, 0.5], [0.2, 0.9]]
    assert [t.overrides["bounds.beta"] for t in trials] == betas
    assert trials[0].config != trials[1].config
    assert grid["bounds"] == [{"slope": [0.1, 1.0]}]          # the grid itself is left as given
