"""The editor's API under mutated requests (fuzz kind ``api``): every answer is 2xx/3xx or a 4xx with a message.

Hypothesis makes the mutations (JSON values of any type, size and depth, path and query values, uploads of any
bytes and names); each request runs in the kind's limited worker (one module-scoped :class:`Runner`) against
its editor app, as ``python -m benchmarks --fuzz`` runs them.
"""

from __future__ import annotations

import base64
import json

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from benchmarks.fuzz import Crash, Runner
from benchmarks.fuzz import api as kind


def fuzz(n: int) -> settings:
    """A small CI budget of ``n`` examples; no deadline (a request can take a second)."""
    return settings(max_examples=n, deadline=None, database=None,
                    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])  # fmt: skip


@pytest.fixture(scope="module")
def runner():
    with Runner("api", mem_gb=4.0, timeout_s=90.0) as r:
        yield r


def _spec(method: str, path: str, body: bytes = b"", ctype: str | None = None, params=None, headers=None) -> dict:
    h = {"x-drawover-token": kind.TOKEN, **(headers or {})}
    if ctype is not None:
        h["content-type"] = ctype
    return {"method": method, "path": path, "params": params or {}, "headers": h,
            "body": base64.b64encode(body).decode()}  # fmt: skip


def _check(runner, label: str, spec: dict):
    out = runner.run(kind.request_case(label, spec))
    assert out.outcome in ("accepted", "refused"), (label, out)
    return out


json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.sampled_from([2**63, -(2**63), 10**400, 10**4000])
    | st.floats(allow_nan=True, allow_infinity=True) | st.text(max_size=40),
    lambda children: st.lists(children, max_size=6) | st.dictionaries(st.text(max_size=8), children, max_size=4),
    max_leaves=12,
)  # fmt: skip

JSON_ROUTES = [(m, t, b) for m, t, _q, b in kind.ROUTES if isinstance(b, dict)] + [
    ("POST", "/api/examples/{frame}/pose", op) for op in kind.POSE_OPS
]
FIELDS = ["frame", "before", "after", "gesture", "op", "joint", "angles", "target", "chain", "delta", "value",
          "index", "joints", "root", "xy", "mesh_xy", "side", "auto_anchors", "discard", "action"]  # fmt: skip


@fuzz(30)
@given(route=st.sampled_from(JSON_ROUTES), field=st.sampled_from(FIELDS), value=json_values,
       frame=st.sampled_from([30, 70, 40]), drop=st.booleans())  # fmt: skip
def test_json_bodies_with_any_value_are_answered_cleanly(runner, route, field, value, frame, drop):
    method, template, body = route
    body = dict(body)
    if drop and body:
        body.pop(next(iter(body)))
    body[field] = value
    path = template.replace("{frame}", str(frame)).replace("{index}", "0")
    text = json.dumps(body, allow_nan=True).encode()
    _check(runner, f"{method} {template} {field}", _spec(method, path, text, "application/json"))


@fuzz(15)
@given(route=st.sampled_from(kind.ROUTES), part=st.text(max_size=30) | st.integers().map(str),
       key=st.sampled_from(["frame", "mode", "style", "scale", "download", "quick", "curves", "force", "anchors"]),
       qvalue=st.text(max_size=30) | st.floats(allow_nan=True).map(str))  # fmt: skip
def test_any_path_and_query_values_are_answered_cleanly(runner, route, part, key, qvalue):
    method, template, query, body = route
    from urllib.parse import quote

    safe = quote(part, safe="") or "_"  # as a browser sends it (the client refuses raw control characters)
    path = template
    for name in ("frame", "index", "name", "job_id"):
        path = path.replace("{" + name + "}", safe)
    params = {**{k: str(v) for k, v in query.items()}, key: qvalue}
    data, ctype = (b"{}", "application/json") if isinstance(body, dict) else (b"", None)
    _check(runner, f"{method} {template} {key}", _spec(method, path, data, ctype, params))


@fuzz(12)
@given(data=st.binary(max_size=3000) | st.just(kind._png(kind.W, kind.H)), name=st.none() | st.text(max_size=300),
       route=st.sampled_from(["/api/examples/30/drawing", "/api/frames/50/drawing"]))  # fmt: skip
def test_uploads_of_any_bytes_and_name_are_answered_cleanly(runner, data, name, route):
    parts = [('Content-Disposition: form-data; name="file"; filename="d.png"\r\nContent-Type: image/png', data)]
    if name is not None:
        parts.append(('Content-Disposition: form-data; name="name"', name.encode("utf-8", "surrogatepass")))
    body, ctype = kind.multipart(parts)
    _check(runner, f"POST {route} upload", _spec("POST", route, body, ctype))


def test_the_kinds_own_cases_are_answered_cleanly(runner):
    import numpy as np

    outs = [runner.run(c) for c in kind.cases(np.random.default_rng(7), 40)]
    bad = [o for o in outs if o.outcome not in ("accepted", "refused")]
    assert not bad, bad
    assert {o.outcome for o in outs} == {"accepted", "refused"}  # both happen: the mutations are not all refused


def test_a_good_request_is_accepted_and_a_bad_one_refused_naming_its_field(runner):
    assert _check(runner, "state", _spec("GET", "/api/state")).outcome == "accepted"
    out = _check(runner, "xy", _spec("POST", "/api/examples/30/snap", b'{"xy": "ab"}', "application/json"))
    assert out.outcome == "refused" and out.message.startswith("the click must be [x, y]")
    out = _check(runner, "no token", {**_spec("GET", "/api/state"), "headers": {}})
    assert out.outcome == "refused" and "open the address the editor printed" in out.message


def test_an_answer_500_or_a_4xx_without_a_message_is_a_crash(monkeypatch, tmp_path):
    """Negative control of the target's classification, with a stand-in client."""

    class Answer:
        def __init__(self, status, body):
            self.status_code, self.text, self._body = status, json.dumps(body), body

        def json(self):
            return self._body

    for status, body, expected in ((500, {"error": "boom"}, Crash), (404, {}, Crash), (422, {"error": "x"}, None),
                                   (200, {}, None)):  # fmt: skip
        monkeypatch.setattr(kind, "client", lambda status=status, body=body: type(
            "C", (), {"request": lambda self, *a, **k: Answer(status, body)})())  # fmt: skip
        case = kind.request_case("t", _spec("GET", "/api/state"))
        if expected is Crash:
            with pytest.raises(Crash):
                kind.target(case, tmp_path)
        elif status >= 400:
            from drawover.errors import DrawoverError

            with pytest.raises(DrawoverError):
                kind.target(case, tmp_path)
        else:
            kind.target(case, tmp_path)


def test_the_route_table_is_every_route_of_the_editor():
    """Every route the editor declares is fuzzed (the table would miss a route added later)."""
    import re

    from drawover.editor import routes, safety_api, server

    text = "".join(open(m.__file__).read() for m in (server, routes, safety_api))
    declared = {(m.upper(), p) for m, p in re.findall(r'@app\.(get|post|patch|delete)\("([^"]+)"', text)}
    declared = {(m, re.sub(r":path\}", "}", p)) for m, p in declared}
    table = {(m, t) for m, t, _q, _b in kind.ROUTES}
    assert declared - table == set(), declared - table
