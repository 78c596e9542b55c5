"""Where the compiled kernels are cached, and the cache that ships with the package.

numba compiles smap's kernels (``cache=True``) on first use: about a minute of CPU for all
of them, which a fresh install would pay on its first command. The package therefore
ships them compiled (``smap_core/_kernels``, made by ``scripts/build_kernel_cache.py``)
for the x86-64-v3 instruction set (AVX2 and FMA: every x86 server and desktop CPU since
about 2015; the kernels run as fast as for the host's own CPU name, measured on an AMD
EPYC: ``pj`` 0.085 against 0.083 ms per box at order 2, 0.213 against 0.217 at order 3).

Importing this module, before any kernel is decorated, does two things:

* **The code generator's CPU.** Where the host has the x86-64-v3 features and neither
  ``NUMBA_CPU_NAME`` nor ``NUMBA_CPU_FEATURES`` is set, numba generates code for
  ``x86-64-v3`` (its cache entries are keyed by the CPU name and features, so entries for
  the host's own name would never match another machine). Elsewhere numba keeps the host
  CPU and compiles on first use as before.
* **The cache's place and freshness.** The kernels of smap's modules are cached in
  ``<user cache>/smap/kernels-<stamp>`` (``$XDG_CACHE_HOME``, else ``~/.cache``; under
  ``NUMBA_CACHE_DIR`` when that is set, without the shipped entries), filled from the
  shipped cache the first time. ``<stamp>`` is the SHA-256 of the sources of every kernel
  module (:data:`KERNEL_MODULES`) and of numba's version: numba alone keys a kernel on its
  own file, not on the functions it inlines from other modules (``rounding.up1``), so an
  edit there could leave an old kernel in use; here any edit of any kernel module starts
  a new cache. A folder that cannot be written falls back to numba's own locators.

A shipped entry that does not match (another numba, another Python, a CPU without
x86-64-v3) is simply not used: the kernel compiles as before. Nothing here changes a
result: the same source compiled for another CPU name computes the same bits
(``fastmath=False``: IEEE semantics, no contraction).
"""

from __future__ import annotations

import functools
import hashlib
import os
import platform
import shutil
import tempfile
from pathlib import Path

import numba
from numba.core import caching, config

PACKAGE = Path(__file__).resolve().parent
SHIPPED = PACKAGE / "_kernels"
"""The compiled kernels shipped with the package (one folder per kernel module's subpackage)."""
STAMP_FILE = "STAMP"
"""In :data:`SHIPPED`: the stamp the shipped kernels were compiled for."""
PORTABLE_CPU = "x86-64-v3"
_V3_FEATURES = frozenset({"avx", "avx2", "bmi", "bmi2", "f16c", "fma", "lzcnt", "movbe", "xsave",
                          "cx16", "popcnt", "sse3", "sse4.1", "sse4.2", "ssse3", "sahf"})
KERNEL_MODULES = (
    "arith/rounding.py", "arith/interval_kernels.py", "arith/interval_det.py", "arith/regularity.py",
    "arith/taylor_space.py", "arith/tm_ops.py", "arith/tm_kernels.py", "arith/svd_kernels.py", "robot/float_kernels.py", "robot/interval_tape.py",
    "maps/query.py", "_kernel_cache.py",
)
"""Every module of ``smap_core`` that compiles kernels, and those whose functions they
inline (``tests/test_kernel_cache.py`` checks that none is missing)."""


def portable_cpu_possible() -> bool:
    """Whether this host can run x86-64-v3 code (and numba was left to choose the CPU)."""
    if os.environ.get("NUMBA_CPU_NAME") or os.environ.get("NUMBA_CPU_FEATURES"):
        return False
    if platform.machine().lower() not in ("x86_64", "amd64"):
        return False
    try:
        import llvmlite.binding as ll

        host = {name for name, on in ll.get_host_cpu_features().items() if on}
    except Exception:  # pragma: no cover - llvmlite without feature detection
        return False
    return _V3_FEATURES <= host


def _select_cpu() -> None:
    if config.CPU_NAME is None and portable_cpu_possible():
        config.CPU_NAME = PORTABLE_CPU
        config.CPU_FEATURES = ""


@functools.lru_cache(maxsize=None)
def source_digest() -> str:
    """SHA-256 (hex) of the kernel modules' sources."""
    h = hashlib.sha256()
    for rel in KERNEL_MODULES:
        h.update(rel.encode())
        h.update((PACKAGE / rel).read_bytes())
    return h.hexdigest()


@functools.lru_cache(maxsize=None)
def stamp() -> str:
    """SHA-256 (hex) of the kernel modules' sources and numba's version: the cache's key."""
    return hashlib.sha256(f"{source_digest()} numba {numba.__version__}".encode()).hexdigest()


def shipped_stamp() -> dict[str, str]:
    """What the shipped kernels were compiled from: ``sources``, ``numba``, ``stamp`` (empty if none)."""
    try:
        lines = (SHIPPED / STAMP_FILE).read_text().split("\n")
    except OSError:
        return {}
    return dict(line.split(" ", 1) for line in lines if " " in line)


def stamp_text() -> str:
    """The content of the shipped ``STAMP`` file for this source version and numba."""
    return f"sources {source_digest()}\nnumba {numba.__version__}\nstamp {stamp()}\n"


def _writable(path: Path) -> bool:
    try:
        path.mkdir(parents=True, exist_ok=True)
        tempfile.TemporaryFile(dir=path).close()
        return True
    except OSError:
        return False


def _seed(root: Path) -> None:
    """Fill a new cache folder from the shipped kernels (copied aside, then renamed: two
    processes starting at once never see half a folder)."""
    if shipped_stamp().get("stamp") != stamp():
        return
    tmp = Path(tempfile.mkdtemp(prefix=root.name + ".", dir=root.parent))
    try:
        shutil.copytree(SHIPPED, tmp, dirs_exist_ok=True)
        os.replace(tmp, root)
    except OSError:
        shutil.rmtree(tmp, ignore_errors=True)


@functools.lru_cache(maxsize=None)
def cache_root() -> Path | None:
    """The folder of this source version's kernels (see the module docstring), or None."""
    if os.environ.get("SMAP_KERNEL_CACHE"):  # scripts/build_kernel_cache.py: an empty folder of its own
        root = Path(os.environ["SMAP_KERNEL_CACHE"])
        return root if _writable(root) else None
    if config.CACHE_DIR:
        root = Path(config.CACHE_DIR) / f"smap-kernels-{stamp()[:16]}"
        return root if _writable(root) else None
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "smap"
    root = base / f"kernels-{stamp()[:16]}"
    if not root.exists() and _writable(base):
        _seed(root)
    return root if _writable(root) else None


class SmapLocator(caching._CacheLocator):
    """numba cache locator for the kernels of ``smap_core`` (see the module docstring)."""

    def __init__(self, py_func, py_file: str, root: Path):
        self._lineno = py_func.__code__.co_firstlineno
        rel = Path(py_file).resolve().relative_to(PACKAGE)
        self._cache_path = str(root / rel.parent)

    def get_cache_path(self) -> str:
        return self._cache_path

    def get_source_stamp(self) -> str:
        return stamp()

    def get_disambiguator(self) -> str:
        return str(self._lineno)

    @classmethod
    def from_function(cls, py_func, py_file):
        try:
            Path(py_file).resolve().relative_to(PACKAGE)
        except (ValueError, OSError):
            return None
        root = cache_root()
        if root is None:
            return None
        self = cls(py_func, py_file, root)
        try:
            self.ensure_cache_path()
        except OSError:
            return None
        return self


def _install() -> None:
    _select_cpu()
    impl = getattr(caching, "CacheImpl", None) or getattr(caching, "_CacheImpl", None)  # renamed in numba 0.61
    if impl is not None and SmapLocator not in impl._locator_classes:
        impl._locator_classes.insert(0, SmapLocator)


_install()
