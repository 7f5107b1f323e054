"""The event-stream parser, however the stream is cut into chunks."""

from __future__ import annotations

from gearuq.sse import Event, SSEParser

STREAM = (
    b": keep-alive\n"
    b"event: status\r\n"
    b'data: {"status":"running","note":"\xc3\xa9t\xc3\xa9"}\r\n'
    b"\r\n"
    b"event: progress\rdata: one\rdata: two\rid: 7\r\r"
    b"data: plain\n"
    b"retry: 1500\n"
    b"\n"
    b"event: ignored-because-no-data\n\n"
    b"data:no-space\n\n"
)
EXPECTED = [
    Event("status", '{"status":"running","note":"\u00e9t\u00e9"}'),
    Event("progress", "one\ntwo", "7"),
    Event("message", "plain", "7"),
    Event("message", "no-space", "7"),
]


def parse(chunks) -> list:
    parser = SSEParser()
    events = []
    for chunk in chunks:
        events.extend(parser.feed(chunk))
    assert parser.retry_ms == 1500
    return events


def test_whole_stream() -> None:
    assert parse([STREAM]) == EXPECTED


def test_every_split_in_two() -> None:
    for i in range(len(STREAM) + 1):
        assert parse([STREAM[:i], STREAM[i:]]) == EXPECTED, f"split at {i}"


def test_byte_by_byte() -> None:
    assert parse([STREAM[i : i + 1] for i in range(len(STREAM))]) == EXPECTED


def test_an_unfinished_event_is_not_dispatched() -> None:
    assert SSEParser().feed(b"event: status\ndata: x\n") == []
