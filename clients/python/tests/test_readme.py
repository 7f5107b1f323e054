"""The repository README's Python example runs as written (matplotlib's Agg backend, in a temp dir)."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import REPO


def readme_example() -> str:
    """The first python block of the README's "Python client" section."""
    text = (REPO / "README.md").read_text()
    section = text.split("\n## Python client\n", 1)[1].split("\n## ", 1)[0]
    match = re.search(r"```python\n(.*?)```", section, re.S)
    assert match, "the Python client section has no python example"
    return match.group(1)


def test_readme_example_submits_waits_and_plots(service: str, tmp_path: Path) -> None:
    pytest.importorskip("matplotlib", reason="matplotlib is not installed: the README example is not run")
    code = readme_example()
    assert len(code.strip().splitlines()) == 5
    assert '"http://127.0.0.1:8080"' in code
    (tmp_path / "examples").mkdir()
    shutil.copy(REPO / "examples" / "quick.json", tmp_path / "examples" / "quick.json")
    env = dict(os.environ, MPLBACKEND="Agg")
    run = subprocess.run([sys.executable, "-c", code.replace("http://127.0.0.1:8080", service)],
                         cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)  # fmt: skip
    assert run.returncode == 0, run.stderr
    assert "100%" in run.stderr and "succeeded" in run.stderr
    png = (tmp_path / "x1.png").read_bytes()
    assert png.startswith(b"\x89PNG\r\n\x1a\n") and len(png) > 10_000
