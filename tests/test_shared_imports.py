"""shared/ is imported by the sim's environment too: numpy 1.23, no OpenCV, no torch."""

import subprocess
from pathlib import Path

import pytest

from tests.procs import REPO, SIM_PYTHON

CHECK = """
import sys
sys.modules['cv2'] = None      # importing them now raises ImportError
sys.modules['torch'] = None
import importlib, pathlib, numpy
for path in sorted(pathlib.Path('shared').glob('*.py')):
    importlib.import_module('shared.' + path.stem)
print('numpy', numpy.__version__)
"""


@pytest.mark.skipif(not Path(SIM_PYTHON).exists(), reason="the sim environment is not set up (make setup)")
def test_every_shared_module_imports_in_the_sim_environment_without_opencv_or_torch():
    result = subprocess.run([SIM_PYTHON, "-c", CHECK], cwd=REPO, capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    assert "numpy 1.23" in result.stdout
