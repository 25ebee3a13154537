"""A small age study for the command-level tests: a 4-subject cohort and a config of one model."""
import pytest

from torchskin.faces import CohortOptions, synthetic_cohort

SMALL = ("models: [lambertian]\nclassification: {permutations: 19, repeats: 1, pairs: [[20, 50]]}\n"
         "cohort: {subjects: 4, size: 48}\n")


@pytest.fixture(scope="module")
def cohort(tmp_path_factory):
    """A rendered 4-subject cohort, once per test module."""
    return synthetic_cohort(tmp_path_factory.mktemp("study") / "cohort", CohortOptions(subjects=4, size=48, seed=2),
                            progress=False)


@pytest.fixture
def config(tmp_path):
    """The path of a study config holding :data:`SMALL`."""
    path = tmp_path / "study.yaml"
    path.write_text(SMALL)
    return path
