"""Every Python block of README.md and docs/*.md runs as written.

Blocks of one file share a namespace and run in order (a later block may use
an earlier one's names), in a temporary working directory. A block that
should not run must not be marked ``python``.
"""

from __future__ import annotations

import re
from pathlib import Path

import matplotlib
import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
BLOCK = re.compile(r"^```python\n(.*?)^```", re.S | re.M)


def _blocks(path: Path) -> list[str]:
    return BLOCK.findall(path.read_text(encoding="utf-8"))


def test_the_readme_has_python_examples():
    assert len(_blocks(ROOT / "README.md")) >= 2


@pytest.mark.parametrize("path", [p for p in DOCS if _blocks(p)], ids=lambda p: p.name)
def test_every_python_block_runs(path, tmp_path, monkeypatch):
    matplotlib.use("Agg")
    monkeypatch.chdir(tmp_path)
    namespace: dict = {"__name__": f"docs_{path.stem}"}
    for k, block in enumerate(_blocks(path)):
        code = compile(block, f"{path.name}[python block {k}]", "exec")
        exec(code, namespace)  # a failing example fails here, naming the file and block
    import matplotlib.pyplot as plt

    plt.close("all")
