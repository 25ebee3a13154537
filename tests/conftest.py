import os
from pathlib import Path

import pytest
import torch

REPO = Path(__file__).resolve().parents[1]

# One torch thread per test process, as the commands default to: the suite's tensors are small, and
# where other work shares the cores two threads wait for each other at every operation (the results
# page's Threads table). pytest-xdist's workers (-n) use the cores instead.
torch.set_num_threads(1)


def data_root() -> Path:
    return Path(os.environ.get("TORCHSKIN_DATA", REPO.parent / "shared" / "data"))


def require_data(*parts: str) -> Path:
    """Path to a file of the real data, or skip naming the missing file and the data guide."""
    path = data_root().joinpath(*parts)
    if not path.exists():
        pytest.skip(f"missing TORCHSKIN_DATA/{'/'.join(parts)} (looked in {data_root()}) — see docs/data.md")
    return path


DEVICES = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])
