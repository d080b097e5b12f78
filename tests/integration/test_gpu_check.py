"""benchmarks/gpu_check.py --device cpu --quick: every step of the GPU check passes on the CPU and is a row."""

import subprocess
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[2] / "benchmarks" / "gpu_check.py"


@pytest.mark.slow
def test_the_quick_cpu_form_passes_and_prints_the_table(tmp_path):
    done = subprocess.run([sys.executable, str(SCRIPT), "--device", "cpu", "--quick", "--out", str(tmp_path)],
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    table = (tmp_path / "gpu_check.md").read_text()
    rows = [line for line in table.splitlines() if line.startswith("| ") and not line.startswith("| step")]
    assert len(rows) == 10 and not any("FAILED" in row for row in rows)
    for needle in ("paper-scale step", "inference", "smoke continual run", "torchrun", "ONNX"):
        assert needle in table
    assert "largest difference of the error matrices 0.0000 px" in table  # the CPU against itself
