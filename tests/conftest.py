import os
import signal
from pathlib import Path

import pytest
import torch

REPO = Path(__file__).resolve().parents[1]

# One torch thread per test process, as the commands default to: the suite's tensors are small, and
# where other work shares the cores two threads wait for each other at every operation (the results
# page's Threads table). pytest-xdist's workers (-n) use the cores instead.
torch.set_num_threads(1)

# A suite started in the background of a shell (``pytest &``, ``nohup``) inherits SIGINT ignored, and
# the interrupt tests would see no KeyboardInterrupt. Python's own handler is installed instead; the
# commands the tests start inherit the default disposition (a handled signal is reset at exec).
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)


def data_root() -> Path | None:
    """The real data's folder, ``$TORCHSKIN_DATA``; None when it is not set."""
    root = os.environ.get("TORCHSKIN_DATA")
    return Path(root) if root else None


def require_data(*parts: str) -> Path:
    """Path to a file of the real data, or skip naming the missing file and the data guide."""
    root = data_root()
    if root is None:
        pytest.skip(f"missing TORCHSKIN_DATA/{'/'.join(parts)}: TORCHSKIN_DATA is not set — see docs/data.md")
    path = root.joinpath(*parts)
    if not path.exists():
        pytest.skip(f"missing TORCHSKIN_DATA/{'/'.join(parts)} (looked in {root}) — see docs/data.md")
    return path


DEVICES = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])
