"""The README's first screen works as written: its Python example runs, its commands exist."""

from __future__ import annotations

import re
import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()


def test_the_python_example_runs() -> None:
    blocks = re.findall(r"```python\n(.*?)```", README, flags=re.S)
    assert blocks, "the README has a Python example"
    code = blocks[0]
    assert len([ln for ln in code.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]) <= 7
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=240)
    assert out.returncode == 0, out.stderr[-2000:]
    clearance = float(out.stdout.split()[0])
    assert 0.0 < clearance < 1.0  # a radius in rad, certified by the shipped map
    assert "certify_clearance" in code  # the on-demand certificate is named beside it


def test_the_set_up_commands_exist() -> None:
    assert ".venv/bin/pip install -e . && .venv/bin/smap-explorer" in README
    assert "bash scripts/test.sh" in README and (ROOT / "scripts" / "test.sh").is_file()
    scripts = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]
    assert scripts["smap-explorer"] == "app.__main__:main"


def test_the_linked_files_exist() -> None:
    links = re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", README)
    assert "docs/screenshots/explorer-spatial6-full.png" in links
    missing = [p for p in links if not p.startswith("http") and not (ROOT / p).exists()]
    assert not missing, missing
