"""Background jobs, what the server says it did, and the first-launch warm-up (no browser).

The job runner is checked with work that blocks on events (so the order of things is known, not timed); the
server's use of it with two requests in flight at once (httpx's ASGI transport, one event loop).
"""

from __future__ import annotations

import asyncio
import threading
import time
import warnings

import httpx
import pytest

from drawover.editor.jobs import JobCancelled, JobRunner
from drawover.editor.server import create_app
from drawover.editor.session import Session
from drawover.editor.warmup import SLOW_S, Warmup

with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    from fastapi.testclient import TestClient

W, H = 320, 240


@pytest.fixture
def runner():
    r = JobRunner()
    yield r
    r.shutdown()


@pytest.fixture
def session(fixed_camera_shot):
    s = Session(fixed_camera_shot)
    yield s
    s.close()


# ----------------------------------------------------------------------------------------------- the runner


def test_a_newer_job_supersedes_the_older_at_once_and_starts_after_it_stops(runner):
    release, order = threading.Event(), []

    def slow(job):
        order.append("old started")
        release.wait(10)
        job.check()  # superseded meanwhile: stops here
        order.append("old finished")  # never reached
        return "old"

    def fast(job):
        order.append("new started")
        return "new"

    old = runner.submit("preview", 30, "old", slow)
    while not order:
        threading.Event().wait(0.005)
    new = runner.submit("preview", 30, "new", fast)
    with pytest.raises(JobCancelled, match="superseded"):
        old.future.result(timeout=1)  # answered at once, while its work still runs
    assert order == ["old started"] and not new.done  # the new one waits for the old to stop
    release.set()
    assert new.future.result(timeout=5) == "new"
    assert order == ["old started", "new started"]
    assert old.state == "cancelled" and new.state == "done"


def test_a_chain_of_supersessions_holds_no_worker_while_it_waits(runner):
    """Drag previews supersede each other faster than the first one stops: the workers stay free for the others."""
    release, started = threading.Event(), threading.Event()

    def slow(job):
        started.set()
        release.wait(10)
        job.check()

    runner.submit("preview", 30, "first", slow)
    started.wait(5)
    last = None
    for i in range(12):  # more than the 4 workers
        last = runner.submit("preview", 30, f"drag {i}", lambda job, i=i: i)
    other = runner.submit("fit", 50, "a fit elsewhere", lambda job: "fitted")
    assert other.future.result(timeout=5) == "fitted"  # a worker was free: the waiting previews hold none
    release.set()
    assert last.future.result(timeout=5) == 11  # the newest preview runs once the first one stopped


def test_jobs_of_another_key_or_kind_are_not_superseded(runner):
    release = threading.Event()
    a = runner.submit("preview", 30, "a", lambda job: release.wait(10) and "a")
    b = runner.submit("preview", 70, "b", lambda job: "b")
    c = runner.submit("trace", 30, "c", lambda job: "c")
    assert b.future.result(timeout=5) == "b" and c.future.result(timeout=5) == "c"
    assert not a.done  # still running: nothing superseded it
    release.set()
    assert a.future.result(timeout=5) == "a"


def test_an_identical_request_joins_the_running_job(runner):
    release, calls = threading.Event(), []

    def work(job):
        calls.append(1)
        release.wait(10)
        return len(calls)

    first = runner.submit("stylize", None, "solve", work, inputs=7)
    second = runner.submit("stylize", None, "solve", work, inputs=7)
    assert second is first
    third_inputs_differ = runner.submit("stylize", None, "solve", work, inputs=8)
    assert third_inputs_differ is not first and first.done  # a new state supersedes the old solve
    release.set()
    assert third_inputs_differ.future.result(timeout=5) == 2  # two solves ran, not three


def test_cancel_stops_the_work_at_its_next_check_and_active_lists_what_runs(runner):
    started, release, steps = threading.Event(), threading.Event(), []

    def work(job):
        job.set_step("step 1")
        started.set()
        release.wait(10)
        steps.append("after the wait")
        job.set_step("step 2")  # raises: cancelled
        steps.append("step 2 done")

    job = runner.submit("fit", 30, "fitting the pose", work)
    started.wait(5)
    (row,) = runner.active()
    assert row["label"] == "fitting the pose" and row["step"] == "step 1" and row["state"] == "running"
    assert row["elapsed_s"] >= 0 and row["id"] == job.id
    assert runner.cancel(job.id)
    release.set()
    job.ended.wait(5)
    assert steps == ["after the wait"]
    assert runner.active() == [] and not runner.cancel(job.id)  # nothing left to cancel


def test_a_failing_job_hands_its_error_to_whoever_waits(runner):
    def work(job):
        raise ValueError("no ink near anchor 3")

    job = runner.submit("trace", 30, "trace", work)
    with pytest.raises(ValueError, match="anchor 3"):
        job.future.result(timeout=5)
    assert job.state == "failed"


# ----------------------------------------------------------------------------------------------- the server


def _two_previews_at_once(session, monkeypatch):
    """Ask for frame 30's preview twice, the second while the first is still being made; both answers."""
    entered, release = threading.Event(), threading.Event()
    real = session.preview_png
    calls = []

    def preview_png(frame, scale=1.0, quick=False):
        calls.append(frame)
        if len(calls) == 1:
            entered.set()
            release.wait(10)
        return real(frame, scale, quick)

    monkeypatch.setattr(session, "preview_png", preview_png)
    app = create_app(session)

    async def go():
        transport = httpx.ASGITransport(app=app)
        async with httpx.AsyncClient(transport=transport, base_url="http://editor") as c:
            first = asyncio.create_task(c.get("/api/examples/30/preview.png?v=1"))
            await asyncio.to_thread(entered.wait, 10)
            second = asyncio.create_task(c.get("/api/examples/30/preview.png?scale=0.5"))  # not the same work
            r1 = await first  # answered before the first computation ends
            release.set()
            return r1, await second

    return asyncio.run(go()), calls


def test_a_second_preview_request_supersedes_the_first(session, monkeypatch):
    (r1, r2), calls = _two_previews_at_once(session, monkeypatch)
    assert r1.status_code == 409 and r1.json()["superseded"] is True, r1.text
    assert r2.status_code == 200 and r2.content[:4] == b"\x89PNG"
    assert calls == [30, 30]


def test_dragging_an_anchor_to_where_it_is_says_it_did_not_change(session):
    with TestClient(create_app(session)) as c:
        a = session.doc["examples"][0]["anchors"][0]
        v = session.version
        r = c.patch("/api/examples/30/anchors/0", json={"xy": [a["xy"][0] - 25, a["xy"][1] + 20]})
        assert r.json()["changed"] is True and session.version == v + 1  # a real move (the negative control)
        placed = r.json()["anchors"][0]["xy"]
        r = c.patch("/api/examples/30/anchors/0", json={"xy": [placed[0] + 0.3, placed[1] - 0.2]})
        assert r.status_code == 200, r.text
        assert r.json()["changed"] is False and session.version == v + 1  # snapped back: no edit
        assert r.json()["anchors"][0]["xy"] == placed
        c.post("/api/undo")
        assert session.doc["examples"][0]["anchors"][0] == a  # one undo step: the real move only


def test_dragging_an_anchor_off_the_picture_is_refused_and_changes_nothing(session):
    with TestClient(create_app(session)) as c:
        before = [dict(a) for a in session.doc["examples"][0]["anchors"]]
        r = c.patch("/api/examples/30/anchors/0", json={"xy": [W + 40, 100]})
        assert r.status_code == 422 and "outside" in r.json()["error"] and "click inside" in r.json()["error"]
        assert session.doc["examples"][0]["anchors"] == before


def test_a_cancelled_fit_leaves_the_pose_as_it_was(session, monkeypatch, partial_fit):
    import drawover.stylize.pose_fit as pose_fit

    fake = pose_fit.fit_pose
    entered, release = threading.Event(), threading.Event()

    def slow_fit(*args, **kw):
        entered.set()
        release.wait(10)
        return fake(*args, **kw)

    monkeypatch.setattr(pose_fit, "fit_pose", slow_fit)
    pose = session.doc["examples"][0].get("pose")
    app = create_app(session)

    async def go():
        async with httpx.AsyncClient(transport=httpx.ASGITransport(app=app), base_url="http://editor") as c:
            fit = asyncio.create_task(c.post("/api/examples/30/pose", json={"op": "fit"}))
            await asyncio.to_thread(entered.wait, 10)
            (job,) = (await c.get("/api/jobs")).json()["jobs"]
            assert job["kind"] == "fit" and "fitting the pose of frame 30" in job["label"]
            assert (await c.delete(f"/api/jobs/{job['id']}")).status_code == 200
            release.set()
            r = await fit
            await asyncio.to_thread(app.state.jobs.get(job["id"]).ended.wait, 10)
            return r, await c.delete(f"/api/jobs/{job['id']}")

    r, again = asyncio.run(go())
    assert r.status_code == 409 and "cancelled" in r.json()["error"] and r.json()["superseded"] is False
    assert session.doc["examples"][0].get("pose") == pose and session.fitting is None
    assert again.status_code == 404 and "nothing to cancel" in again.json()["error"]


def test_after_an_export_the_stylized_frames_need_no_second_solve(session, monkeypatch):
    import drawover.editor.preview as preview_module  # where the session stylizes

    with TestClient(create_app(session)) as c:
        assert c.post("/api/export").status_code == 200
        session.export.wait(600)
        assert c.get("/api/export").json()["state"] == "done"

        def no_second_solve(*args, **kw):
            raise AssertionError("the stylized frame solved the shot again")

        monkeypatch.setattr(preview_module, "stylize", no_second_solve)
        r = c.get("/api/frame.png?frame=30&mode=stylized")
        assert r.status_code == 200, r.text
        assert r.content[:4] == b"\x89PNG"
        # negative control: after an edit the old solve is not used (it would be the wrong state)
        a = session.doc["examples"][0]["anchors"][0]
        c.patch("/api/examples/30/anchors/0", json={"xy": [a["xy"][0] - 25, a["xy"][1] + 20]})
        with pytest.raises(AssertionError, match="solved the shot again"):
            c.get("/api/frame.png?frame=30&mode=stylized")


# ----------------------------------------------------------------------------------------------- warm-up


def test_the_warm_up_runs_the_first_requests(session):
    app = create_app(session)
    with TestClient(app) as c:
        assert c.get("/api/warmup").json()["state"] == "idle"
        warm: Warmup = app.state.warmup
        warm.start()
        warm.wait(600)
        st = c.get("/api/warmup").json()
        assert st["state"] == "done" and st["step"] == st["steps"] == len(warm.steps) == 5
        # the work it did is the session's own: the preview it made is the one the page gets next
        assert session.cache.count("preview") == 1


def test_the_warm_up_reports_its_slow_steps_and_nothing_when_fast(session):
    slow = Warmup(session)
    slow.steps = [(f"step {k}", lambda: time.sleep(SLOW_S + 0.2)) for k in "abc"]
    lines: list[str] = []
    slow.start(lines.append)
    slow.wait(30)
    assert [ln.split(": ", 1)[1] for ln in lines[:-1]] == ["step a…", "step b…", "step c…"]
    assert [ln.split("step ")[1].split(":")[0] for ln in lines[:-1]] == ["1/3", "2/3", "3/3"]
    assert lines[-1].startswith("ready")
    fast = Warmup(session)  # a later run: the kernels are cached, the steps take no time
    fast.steps = [(f"step {k}", lambda: None) for k in "abc"]
    quiet: list[str] = []
    fast.start(quiet.append)
    fast.wait(30)
    assert fast.status()["state"] == "done" and quiet == []


def test_a_whole_shot_solve_for_an_older_state_stops_at_its_next_stage(session, monkeypatch):
    import drawover.editor.preview as preview_module  # where the session stylizes

    real, entered, release, stages = preview_module.stylize, threading.Event(), threading.Event(), []

    def stylize(*args, progress=None, **kw):
        stages.append("first stage")
        progress("solving frame 30")
        if len(stages) == 1:  # the first solve waits until a newer state asks for its own
            entered.set()
            release.wait(10)
            progress("solving frame 70")  # superseded meanwhile: stops here
            stages.append("first solve went on")
        return real(*args, progress=progress, **kw)

    monkeypatch.setattr(preview_module, "stylize", stylize)
    app = create_app(session)

    async def go():
        async with httpx.AsyncClient(transport=httpx.ASGITransport(app=app), base_url="http://editor") as c:
            old = asyncio.create_task(c.get("/api/frame.png?frame=30&mode=stylized"))
            await asyncio.to_thread(entered.wait, 10)
            a = session.doc["examples"][0]["anchors"][0]
            await c.patch("/api/examples/30/anchors/0", json={"xy": [a["xy"][0] - 25, a["xy"][1] + 20]})
            new = asyncio.create_task(c.get("/api/frame.png?frame=30&mode=stylized"))
            r_old = await old
            release.set()
            return r_old, await new

    r_old, r_new = asyncio.run(go())
    assert r_old.status_code == 409 and r_old.json()["superseded"] is True
    assert r_new.status_code == 200 and r_new.content[:4] == b"\x89PNG"
    assert "first solve went on" not in stages and len(stages) == 2


def test_cancelling_a_real_fit_stops_its_computing_within_one_iteration_and_writes_nothing(session, monkeypatch):
    """The real pose fit (no fake): once the job is cancelled the solver runs at most the iteration it is in, the
    request is answered 409 and the job's work returns at once; the pose, the undo list and the shot file stay."""
    from drawover.stylize.pose_objective import PoseObjective

    real_lines = PoseObjective.lines
    state = {"n": 0, "at_cancel": None}
    inside = threading.Event()

    def counted_lines(self, *a, **kw):  # one call per outer iteration of the solver
        state["n"] += 1
        if state["n"] == 3:
            inside.set()
        return real_lines(self, *a, **kw)

    monkeypatch.setattr(PoseObjective, "lines", counted_lines)
    pose, shot_bytes = session.doc["examples"][0].get("pose"), session.path.read_bytes()
    app = create_app(session)

    async def go():
        async with httpx.AsyncClient(transport=httpx.ASGITransport(app=app), base_url="http://editor") as c:
            fit = asyncio.create_task(c.post("/api/examples/30/pose", json={"op": "fit"}))
            assert await asyncio.to_thread(inside.wait, 120), "the fit never reached its third iteration"
            (job,) = (await c.get("/api/jobs")).json()["jobs"]
            state["at_cancel"] = state["n"]
            t0 = time.monotonic()
            assert (await c.delete(f"/api/jobs/{job['id']}")).status_code == 200
            r = await fit
            ended = await asyncio.to_thread(app.state.jobs.get(job["id"]).ended.wait, 30)
            return r, ended, time.monotonic() - t0

    r, ended, took = asyncio.run(go())
    assert r.status_code == 409 and "cancelled" in r.json()["error"], r.text
    assert ended and took < 5.0, f"the cancelled fit's work ran on for {took:.1f} s"
    assert state["n"] <= state["at_cancel"] + 1, "the solver went on iterating after the cancel"
    assert session.doc["examples"][0].get("pose") == pose and not session.history.can_undo
    assert session.fitting is None and session.path.read_bytes() == shot_bytes


def test_the_same_real_fit_not_cancelled_iterates_on_past_that_point(session, monkeypatch):
    """Negative control of the test above: uncancelled, the fit runs many more iterations than one past the third."""
    from drawover.stylize.pose_objective import PoseObjective

    real_lines, n = PoseObjective.lines, [0]

    def counted_lines(self, *a, **kw):
        n[0] += 1
        return real_lines(self, *a, **kw)

    monkeypatch.setattr(PoseObjective, "lines", counted_lines)
    session.fit_pose(30)
    assert n[0] > 3 + 1
