"""Root conftest: the namespace the docstring examples of ``torchskin/`` run in (as kornia does)."""
import math

import pytest
import torch


@pytest.fixture(autouse=True)
def _doctest_namespace(doctest_namespace):
    doctest_namespace["torch"] = torch
    doctest_namespace["math"] = math
