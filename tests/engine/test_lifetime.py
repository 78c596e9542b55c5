"""No process outlives its run: pool workers, Dask local workers, the explorer's job.

Each test starts a real run in a new session, waits until its worker processes exist,
kills the run's top process (SIGKILL gives it no chance to clean up; SIGTERM with no
handler neither), and checks that every process it had started is gone within a few
seconds. Without ``smap_core.engine.lifetime`` the workers live on under PID 1.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import psutil
import pytest

ROOT = Path(__file__).resolve().parents[2]
GONE_WITHIN_S = 5.0


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    return env


def _workers(proc: psutil.Process) -> list[psutil.Process]:
    try:
        kids = proc.children(recursive=True)
    except psutil.NoSuchProcess:
        return []
    out = []
    for k in kids:
        try:
            cmd = k.cmdline()
            # spawned workers carry --multiprocessing-fork; forked ones their parent's command line
            if "--multiprocessing-fork" in cmd or cmd == psutil.Process(k.ppid()).cmdline():
                out.append(k)
        except psutil.Error:
            pass
    return out


def _bound(proc: psutil.Process) -> bool:
    """The process runs ``bind_to_parent``'s watch thread (named at the OS level)."""
    from smap_core.engine.lifetime import WATCH_THREAD_NAME

    try:
        return any(Path(f"/proc/{proc.pid}/task/{t.id}/comm").read_text().strip() == WATCH_THREAD_NAME for t in proc.threads())
    except (OSError, psutil.Error):
        return False


def _alive(procs: list[psutil.Process]) -> list[psutil.Process]:
    out = []
    for p in procs:
        try:
            if p.is_running() and p.status() != psutil.STATUS_ZOMBIE:
                out.append(p)
        except psutil.NoSuchProcess:
            pass
    return out


def _kill_and_check(popen: subprocess.Popen, sig: int, n_workers: int, *, start_timeout: float = 90.0, bound: bool = True) -> None:
    """Wait for ``n_workers`` spawned descendants (``bound``: each past its start-up, bound to
    its parent), send ``sig`` to ``popen``, all must die within ``GONE_WITHIN_S``."""
    top = psutil.Process(popen.pid)
    descendants: list[psutil.Process] = []
    try:
        deadline = time.monotonic() + start_timeout
        while len(_workers(top)) < n_workers or (bound and not all(_bound(w) for w in _workers(top))):
            assert popen.poll() is None, f"the run ended before its workers started: {popen.stderr.read().decode()[-2000:]}"
            assert time.monotonic() < deadline, "the workers did not start"
            time.sleep(0.1)
        time.sleep(0.5 if bound else 1.5)  # let the workers start working
        descendants = top.children(recursive=True)
        assert len(descendants) >= n_workers
        os.kill(popen.pid, sig)
        popen.wait(timeout=10)
        t0 = time.monotonic()
        while _alive(descendants) and time.monotonic() - t0 < GONE_WITHIN_S:
            time.sleep(0.05)
        left = [(p.pid, " ".join(p.cmdline())[-80:]) for p in _alive(descendants)]
        assert not left, f"still running {GONE_WITHIN_S} s after the parent's death: {left}"
    finally:
        for p in _alive(descendants) + _alive([top]):
            try:
                p.kill()
            except psutil.Error:
                pass


def _cli(tmp_path: Path, *args: str) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "smap_core.cli", "compute", *args, "--no-checkpoint", "-q", "--out", str(tmp_path / "m.h5")]
    return subprocess.Popen(cmd, cwd=tmp_path, env=_env(), start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)


@pytest.mark.timeout(120)
@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM])
def test_pool_workers_die_with_the_cli(tmp_path: Path, sig: int) -> None:
    _kill_and_check(_cli(tmp_path, "planar3", "--workers", "2"), sig, 2)
    assert not (tmp_path / "m.h5").exists()


@pytest.mark.timeout(150)
def test_dask_local_workers_die_with_the_cli(tmp_path: Path) -> None:
    # Dask's own guard covers idle workers; ours binds a worker at its first task
    _kill_and_check(_cli(tmp_path, "planar3", "--dask-local", "2"), signal.SIGKILL, 2, bound=False)


_JOB_DRIVER = textwrap.dedent("""
    import threading, time
    from app.jobs.compute_job import ComputeJob
    from smap_core.engine.request import MapRequest
    jobs = []
    def start():  # from a callback thread, as the explorer does; the thread then ends
        jobs.append(ComputeJob(MapRequest(robot="spatial6", epsilon=0.001, initial_splits=12), "pool:2",
                               on_progress=lambda p: None, on_done=print, on_error=print))
    t = threading.Thread(target=start)
    t.start(); t.join()
    time.sleep(600)
""")


@pytest.mark.timeout(150)
def test_explorer_job_and_its_pool_die_with_the_explorer(tmp_path: Path) -> None:
    popen = subprocess.Popen([sys.executable, "-c", _JOB_DRIVER], cwd=tmp_path, env=_env(), start_new_session=True,
                             stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    # the job process itself (spawned) and the pool's two workers
    _kill_and_check(popen, signal.SIGKILL, 3)


_ORPHAN_DRIVER = textwrap.dedent("""
    import multiprocessing as mp, os, sys, time
    from smap_core.engine.lifetime import bind_to_parent, parent_token

    def child(parent, pdeathsig):
        # with the kernel's signal, a watch that would not look again for 1000 s: the signal alone
        bind_to_parent(parent, pdeathsig=pdeathsig, poll_s=1000.0 if pdeathsig else 0.1)
        time.sleep(600)

    if __name__ == "__main__":
        p = mp.get_context("spawn").Process(target=child, args=(parent_token(), sys.argv[1] == "1"))
        p.start()
        time.sleep(600)
""")


@pytest.mark.timeout(60)
@pytest.mark.parametrize("pdeathsig", [False, True], ids=["poll-only", "pdeathsig"])
def test_bind_to_parent_each_mechanism_alone(tmp_path: Path, pdeathsig: bool) -> None:
    """The getppid watch alone (other platforms, callback threads) and the kernel's signal alone."""
    script = tmp_path / "driver.py"
    script.write_text(_ORPHAN_DRIVER)
    popen = subprocess.Popen([sys.executable, str(script), "1" if pdeathsig else "0"], cwd=tmp_path, env=_env(),
                             start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _kill_and_check(popen, signal.SIGKILL, 1)


def test_bind_to_parent_exits_when_the_parent_is_already_gone(tmp_path: Path) -> None:
    """A child whose parent died before it was bound exits at once, with ORPHAN_EXIT_STATUS."""
    from smap_core.engine.lifetime import ORPHAN_EXIT_STATUS

    code = "from smap_core.engine.lifetime import bind_to_parent; bind_to_parent(1 if __import__('os').getppid() != 1 else 2); print('survived')"
    res = subprocess.run([sys.executable, "-c", code], env=_env(), capture_output=True, text=True, timeout=30)
    assert res.returncode == ORPHAN_EXIT_STATUS and "survived" not in res.stdout
