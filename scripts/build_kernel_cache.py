"""Compile every kernel into ``smap_core/_kernels``: the compiled kernels the package ships.

    python scripts/build_kernel_cache.py

Run it after any edit of a kernel module (``smap_core._kernel_cache.KERNEL_MODULES``):
``tests/test_kernel_cache.py`` fails while the shipped kernels are older than the sources.
It runs ``smap warm`` in a fresh process whose kernel cache is an empty temporary folder
(``SMAP_KERNEL_CACHE``), on a host with the x86-64-v3 features (the kernels are compiled
for that CPU name, not the host's: see ``smap_core._kernel_cache``), then replaces
``smap_core/_kernels`` with that folder and writes its stamp. About a minute of CPU.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from smap_core import _kernel_cache as kc  # noqa: E402


def main() -> int:
    if not kc.portable_cpu_possible():
        print(f"build_kernel_cache: this host cannot compile for {kc.PORTABLE_CPU} (or NUMBA_CPU_NAME is set)", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory(prefix="smap-kernels-") as tmp:
        env = dict(os.environ, SMAP_KERNEL_CACHE=tmp, PYTHONPATH=str(ROOT))
        env.pop("NUMBA_CACHE_DIR", None)
        check = "from smap_core import _kernel_cache as kc; import numba.core.config as c; assert c.CPU_NAME == kc.PORTABLE_CPU, c.CPU_NAME"
        subprocess.run([sys.executable, "-c", check], env=env, check=True)
        subprocess.run([sys.executable, "-m", "smap_core.cli", "warm"], env=env, check=True, cwd=tmp)
        files = sorted(p for p in Path(tmp).rglob("*") if p.is_file())
        if not any(p.suffix == ".nbc" for p in files):
            print("build_kernel_cache: no kernel was cached", file=sys.stderr)
            return 1
        out = kc.SHIPPED
        staging = out.with_name(out.name + ".new")
        shutil.rmtree(staging, ignore_errors=True)
        shutil.copytree(tmp, staging)
        (staging / kc.STAMP_FILE).write_text(kc.stamp_text())
        shutil.rmtree(out, ignore_errors=True)
        os.replace(staging, out)
    size = sum(p.stat().st_size for p in out.rglob("*") if p.is_file())
    print(f"build_kernel_cache: {len(files)} files, {size / 1e6:.1f} MB in {out.relative_to(ROOT)} (stamp {kc.stamp()[:16]})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
