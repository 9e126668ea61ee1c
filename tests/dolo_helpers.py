"""What the DOLO training tests share: one torch thread, and the committed sample exported as YOLO splits."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
import torch

from dolo.dataset import export

SAMPLE = Path(__file__).parent / "data" / "dolo_sample"
needs_sample = pytest.mark.skipif(not (SAMPLE / "plan.json").exists(), reason="the committed sample is not there")


@pytest.fixture
def one_torch_thread():
    """One torch thread: the tensors here are tiny, and on a shared 2-core machine more threads only contend."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def export_sample(root: Path, val: bool = True) -> Path:
    """A copy of the sample at ``root`` exported with both episodes as train and, with ``val``, the first as val."""
    shutil.copytree(SAMPLE, root)
    plan = json.loads((root / "plan.json").read_text())
    ids = [e["id"] for e in plan["episodes"]]
    export.export_yolo(root, plan, {"train": ids, **({"val": ids[:1]} if val else {})})
    return root
