"""Problem documents become GearuqError subclasses; the token goes with every request.

The first tests provoke each error from the real service (run with --auth none). The answers that need a
particular server state or a proxy in front, a 401, a full queue's 429 with Retry-After and a body that is no
problem document, come from a small stand-in server on 127.0.0.1 that also records the headers of every
request it gets, so these tests pin the client's side of the contract without setting up tokens.
"""

from __future__ import annotations

import json
import threading
import uuid
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Iterator, List

import pytest

import gearuq
from gearuq import Client


def test_negative_std_is_refused_with_its_path(client: Client, quick_spec: dict) -> None:
    spec = json.loads(json.dumps(quick_spec))
    spec["uncertain"][0]["distribution"]["std"] = -0.05
    with pytest.raises(gearuq.InvalidSpec) as caught:
        client.submit(spec)
    e = caught.value
    assert isinstance(e, gearuq.GearuqError)
    assert e.status == 422
    assert e.type == "urn:gearuq:problem:invalid-spec" and e.kind == "invalid-spec"
    assert e.title == "The job spec was refused"
    assert e.detail == "the job spec was refused: 1 problem(s)"
    assert e.errors == [{"path": "uncertain[0].distribution.std", "message": "must be greater than 0"}]
    assert "uncertain[0].distribution.std: must be greater than 0" in str(e)


def test_every_problem_of_a_spec_is_listed(client: Client) -> None:
    spec = {"uncertain": [{"parameter": "wheel_radius", "distribution": {"kind": "normal", "mean": 1, "std": 0}}],
            "solvers": [{"method": "pc", "order": 4}, {"method": "mc"}]}  # fmt: skip
    with pytest.raises(gearuq.InvalidSpec) as caught:
        client.submit(spec)
    paths = [e["path"] for e in caught.value.errors]
    assert paths == ["uncertain[0].distribution.std", "solvers[1].samples"]


def test_missing_job_is_not_found(client: Client) -> None:
    missing = str(uuid.uuid4())
    with pytest.raises(gearuq.NotFound) as caught:
        client.job(missing)
    assert caught.value.status == 404 and caught.value.type == "urn:gearuq:problem:not-found"
    assert missing in caught.value.detail
    with pytest.raises(gearuq.NotFound):
        client.job("not-a-uuid")


def test_bad_query_is_a_bad_request_naming_the_parameter(client: Client) -> None:
    with pytest.raises(gearuq.BadRequest) as caught:
        next(client.list(status="bogus"))  # type: ignore[arg-type]
    assert caught.value.status == 400
    assert [e["path"] for e in caught.value.errors] == ["status"]


class StandIn(BaseHTTPRequestHandler):
    """Answers like a service with token auth and a full queue; records every request's headers."""

    seen: List[dict] = []

    def log_message(self, *args: object) -> None:  # keep pytest's output clean
        pass

    def _send(self, status: int, body: bytes, content_type: str, extra: dict = {}) -> None:  # noqa: B006
        self.send_response(status)
        self.send_header("Content-Type", content_type)
        self.send_header("Content-Length", str(len(body)))
        for k, v in extra.items():
            self.send_header(k, v)
        self.end_headers()
        self.wfile.write(body)

    def _problem(self, status: int, kind: str, title: str, detail: str, extra: dict = {}) -> None:  # noqa: B006
        doc = {"type": f"urn:gearuq:problem:{kind}", "title": title, "status": status, "detail": detail}
        self._send(status, json.dumps(doc).encode(), "application/problem+json", extra)

    def _handle(self) -> None:
        StandIn.seen.append(
            {"method": self.command, "path": self.path, **{k.lower(): v for k, v in self.headers.items()}}
        )
        if "content-length" in self.headers:
            self.rfile.read(int(self.headers["content-length"]))
        if self.headers.get("Authorization") != "Bearer s3cret":
            self._problem(401, "unauthorized", "Unauthorized", "a valid bearer token is required")
        elif self.command == "POST" and self.path == "/v1/jobs":
            self._problem(
                429, "queue-full", "Queue full", "the queue is full (3 jobs); retry later", {"Retry-After": "7"}
            )
        elif self.path == "/v1/jobs/proxy":
            self._send(502, b"<html><body>Bad Gateway</body></html>", "text/html")
        elif self.path.endswith("/events"):
            job = {"id": "j1", "status": "succeeded", "progress": 1.0, "error": None}
            self._send(200, b"event: status\r\ndata: " + json.dumps(job).encode() + b"\r\n\r\n", "text/event-stream")
        elif self.path.startswith("/v1/jobs/j1"):
            job = {"id": "j1", "status": "queued", "progress": 0.0, "attempts": 0, "max_attempts": 3,
                   "cancel_requested": False, "created_at": "2026-01-02T03:04:05.123Z", "spec": {}}  # fmt: skip
            self._send(200, json.dumps(job).encode(), "application/json")
        else:
            self._problem(404, "not-found", "Not found", f"no route for {self.command} {self.path}")

    do_GET = do_POST = _handle


@pytest.fixture
def stand_in() -> Iterator[str]:
    StandIn.seen = []
    server = ThreadingHTTPServer(("127.0.0.1", 0), StandIn)
    thread = threading.Thread(target=server.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True)
    thread.start()
    try:
        yield f"http://127.0.0.1:{server.server_address[1]}"
    finally:
        server.shutdown()
        server.server_close()


def test_token_goes_with_every_request(stand_in: str) -> None:
    client = Client(stand_in, token="s3cret")
    job = client.job("j1")
    assert job.created_at.isoformat() == "2026-01-02T03:04:05.123000+00:00"
    job.wait(progress=False, timeout=10)  # the event stream, then a refresh
    job.cancel()
    with pytest.raises(gearuq.TooManyRequests):
        client.submit({})
    assert [(r["method"], r["path"]) for r in StandIn.seen] == [
        ("GET", "/v1/jobs/j1"),
        ("GET", "/v1/jobs/j1/events"),
        ("GET", "/v1/jobs/j1"),
        ("POST", "/v1/jobs/j1/cancel"),
        ("POST", "/v1/jobs"),
    ]
    assert all(r["authorization"] == "Bearer s3cret" for r in StandIn.seen)
    assert StandIn.seen[1]["accept"] == "text/event-stream"


def test_no_token_is_unauthorized(stand_in: str) -> None:
    with pytest.raises(gearuq.Unauthorized) as caught:
        Client(stand_in).job("j1")
    assert caught.value.status == 401 and caught.value.kind == "unauthorized"
    assert caught.value.detail == "a valid bearer token is required"
    assert "authorization" not in StandIn.seen[0]


def test_full_queue_says_when_to_retry(stand_in: str) -> None:
    with pytest.raises(gearuq.TooManyRequests) as caught:
        Client(stand_in, token="s3cret").submit({"solvers": []})
    e = caught.value
    assert (e.status, e.type, e.title, e.retry_after) == (429, "urn:gearuq:problem:queue-full", "Queue full", 7.0)


def test_an_answer_that_is_no_problem_document_is_still_an_error(stand_in: str) -> None:
    with pytest.raises(gearuq.GearuqError) as caught:
        Client(stand_in, token="s3cret").job("proxy")
    e = caught.value
    assert type(e) is gearuq.GearuqError
    assert e.status == 502 and e.type == "about:blank" and e.title == "Bad Gateway"
    assert "Bad Gateway" in e.detail
