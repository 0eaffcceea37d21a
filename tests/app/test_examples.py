"""The example script and the quick-start notebook run top to bottom."""

import os
import subprocess
import sys

import pytest
from conftest import (
    ROOT,  # noqa: E402
    execute_notebook,
)


def test_quickstart_script():
    out = subprocess.run([sys.executable, os.path.join(ROOT, "examples", "quickstart.py")], capture_output=True,
                         text=True, timeout=600, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    assert "relative L2 error" in out.stdout


@pytest.mark.slow  # ~35 s; by default its imports and names are checked (tests/app/test_notebooks.py)
def test_quickstart_notebook():
    execute_notebook(os.path.join(ROOT, "notebooks", "quickstart.ipynb"), ROOT)
