"""Clients without a browser (viser's websocket protocol, tests/app/helpers/scripted.py): a
client that leaves in the middle of background jobs releases them, and the server goes on."""

from __future__ import annotations

import asyncio
import os
import time

import numpy as np
import pytest

from app.logic.maps import prepare
from app.server import Explorer
from helpers.browser import wait_for
from helpers.scripted import ScriptedClient

pytestmark = pytest.mark.timeout(300)


def _alive(pid: int) -> bool:
    """Whether ``pid`` runs (a zombie does not)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


@pytest.fixture(scope="module")
def explorer(small_spatial_map, tmp_path_factory):
    path = tmp_path_factory.mktemp("maps") / "small.h5"
    small_spatial_map.save(path)
    entry, robot = prepare(str(path), None)
    ex = Explorer(entry, robot, host="127.0.0.1", port=0)
    yield ex
    ex.stop()


def test_a_client_that_leaves_mid_job_releases_its_jobs(explorer) -> None:
    async def scenario():
        client = await ScriptedClient.connect(explorer)
        await client.ready()
        s = client.session
        s.compute.epsilon.value = 0.002  # a computation of many minutes
        s.compute.splits.value = 10
        s.compute.start()
        refine = s.map_file.refine
        refine.half_width.value = 0.05
        refine.epsilon.value = 0.002
        refine.start()
        jobs = [s.compute.job, refine.job]
        assert all(j is not None and j.running for j in jobs), (s.compute.status_md.content, refine.status_md.content)
        await client.close()
        return s, jobs

    s, jobs = asyncio.run(scenario())
    pids = [j.pid for j in jobs]
    wait_for(lambda: s.closed, 30, what="the server to notice the disconnect")
    wait_for(lambda: not any(j.running for j in jobs), 30, what="the jobs to be cancelled")
    assert not any(_alive(p) for p in pids)
    assert not any(j.path.exists() for j in jobs)  # no half-written map left behind
    assert s.client.client_id not in explorer.sessions
    assert not explorer.errors


def test_clients_come_and_go_and_the_server_serves_the_next(explorer) -> None:
    async def scenario():
        readouts = []
        for k in range(3):
            clients = [await ScriptedClient.connect(explorer) for _ in range(3)]
            for c in clients:
                await c.ready()
            c = clients[k]
            before = {id(o): o.session.q.copy() for o in clients}
            lo, hi = c.session.joint_sliders[0].min, c.session.joint_sliders[0].max
            target = round(float(lo + (0.25 + 0.25 * k) * (hi - lo)), 3)
            await c.set_value(c.session.joint_sliders[0], target)
            loop = asyncio.get_running_loop()
            deadline = loop.time() + 30
            while abs(c.session.q[0] - target) > 1e-9 and loop.time() < deadline:
                await asyncio.sleep(0.05)
            assert abs(c.session.q[0] - target) <= 1e-9  # the slider message reached its own session
            for o in clients:  # and no other
                assert o is c or np.array_equal(o.session.q, before[id(o)])
            readouts.append(c.session)
            for c in clients:
                await c.close()
        return readouts

    sessions = asyncio.run(scenario())
    wait_for(lambda: all(s.closed for s in sessions), 30, what="the sessions to close")
    wait_for(lambda: not explorer.sessions, 30, what="every session to be gone")
    assert not explorer.errors


def test_the_readout_never_waits_for_a_proof(explorer) -> None:
    """With the prover busy, a slider move is answered at once with "proving"; the proof of
    that configuration is shown when the prover comes to it, and a proof at rest follows."""
    import threading

    from app.logic.certified import CARRY_FRACTION, LIVE_BUDGET, REST_BUDGET

    gate = threading.Event()

    async def scenario():
        c = await ScriptedClient.connect(explorer)
        await c.ready()
        s = c.session
        wait_for(lambda: s.readout.cert is not None, 60, what="the first certificate")
        r0 = s.readout.cert
        explorer.prover.submit("test-gate", lambda: gate.wait(60))  # the prover is busy until the gate opens
        wait_for(lambda: not explorer.prover.pending("test-gate"), 10, what="the prover to take the gate")
        lo, hi = s.joint_sliders[0].min, s.joint_sliders[0].max
        target = float(r0.q[0] + (2.0 * CARRY_FRACTION * r0.r_lo + 0.05) * (1 if r0.q[0] < 0.5 * (lo + hi) else -1))
        answered = len(s.timings["latency"])
        await c.set_value(s.joint_sliders[0], target)
        wait_for(lambda: len(s.timings["latency"]) > answered, 30, what="the readout of the move")
        shown = s.readout.md.content
        assert s.readout.cert is None and "proving" in shown and abs(s.q[0] - target) < 1e-9, shown
        gate.set()
        wait_for(lambda: s.readout.cert is not None, 60, what="the proof of the new configuration")
        live = s.readout.cert
        assert abs(live.q[0] - target) < 1e-9 and live.carried == 0.0 and live.inside
        assert live.budget == LIVE_BUDGET and "proving" not in s.readout.md.content
        wait_for(lambda: s.readout.cert.budget >= REST_BUDGET, 60, what="the proof at rest")
        rest = s.readout.cert
        assert abs(rest.q[0] - target) < 1e-9 and rest.r_lo >= live.r_lo
        assert len(s.readout.latency) >= 1
        await c.close()

    try:
        asyncio.run(scenario())
    finally:
        gate.set()
    assert not explorer.errors


def test_five_clients_each_get_their_own_readout(explorer) -> None:
    """Five clients connected at once, each moving a joint to its own value: each session's
    readout is that of its own configuration (det J* by pinocchio; the browser version,
    with three pages, is in test_app_browser.py)."""
    from pin_reference import PinocchioRobot

    def own(s, t) -> bool:
        r = s.last_readout
        return abs(s.q[2] - t) < 1e-9 and r is not None and r.det == float(s.robot.det_generalized_jacobian(s.q))

    async def scenario():
        clients = [await ScriptedClient.connect(explorer) for _ in range(5)]
        for c in clients:
            await c.ready()
        slider = clients[0].session.joint_sliders[2]
        targets = [round(float(slider.min + (0.1 + 0.18 * k) * (slider.max - slider.min)), 4) for k in range(5)]
        for c, t in zip(clients, targets):
            await c.set_value(c.session.joint_sliders[2], t)
        loop = asyncio.get_running_loop()
        deadline = loop.time() + 60
        while loop.time() < deadline and not all(own(c.session, t) for c, t in zip(clients, targets)):
            await asyncio.sleep(0.05)
        sessions = [c.session for c in clients]
        for c in clients:
            await c.close()
        return sessions, targets

    sessions, targets = asyncio.run(scenario())
    ref = PinocchioRobot("spatial6")
    for s, t in zip(sessions, targets):
        assert own(s, t), (s.q, t)
        assert s.last_readout.det == pytest.approx(ref.det_generalized_jacobian(s.q), rel=1e-6)
    assert len({s.last_readout.det for s in sessions}) == 5 and len({id(s) for s in sessions}) == 5
    assert not explorer.errors


def test_the_panel_comes_first_then_the_scene(explorer, monkeypatch) -> None:
    """A session's scene (robot, map view, gizmo, grid) is hidden until ``SCENE_REVEAL_S`` after
    its first readout was sent, then shown, and the map view's frame and slice are drawn then:
    the page paints the panel's numbers first."""
    import app.session

    monkeypatch.setattr(app.session, "SCENE_REVEAL_S", 2.0)

    async def scenario():
        client = await ScriptedClient.connect(explorer)
        s = client.session
        hidden_at_start = [n.visible for n in s.scene_roots]
        await client.ready()
        first = s.first_readout_at
        frame_at_first = s.map_view.frame
        loop = asyncio.get_running_loop()
        deadline = loop.time() + 30.0
        while not all(n.visible for n in s.scene_roots):
            assert loop.time() < deadline, "the scene was never shown"
            await asyncio.sleep(0.02)
        shown = time.perf_counter()
        while s.map_view.frame is None or not s.timings["slice"]:
            assert loop.time() < deadline, "the map view was never drawn"
            await asyncio.sleep(0.02)
        await client.close()
        return s, hidden_at_start, first, shown, frame_at_first

    s, hidden_at_start, first, shown, frame_at_first = asyncio.run(scenario())
    assert len(s.scene_roots) == 4 and not any(hidden_at_start)
    assert frame_at_first is None
    assert shown >= first + 2.0
    assert not explorer.errors
