"""A server-sent events parser (the WHATWG event-stream format), fed bytes as they arrive.

Lines end in ``\\n``, ``\\r\\n`` or ``\\r``, and a chunk of the stream may end anywhere, even between the
``\\r`` and the ``\\n`` of one line end, or inside a UTF-8 character; :class:`SSEParser` keeps what it has
not seen the end of.
"""

from __future__ import annotations

import codecs
from dataclasses import dataclass
from typing import List, Optional


@dataclass
class Event:
    """One dispatched event: its type (``message`` unless named), its data lines joined by newlines, its id."""

    event: str
    data: str
    id: Optional[str] = None


class SSEParser:
    """Turns chunks of an event stream into :class:`Event` objects; comments (keep-alives) are dropped."""

    def __init__(self) -> None:
        self._decoder = codecs.getincrementaldecoder("utf-8")(errors="replace")
        self._buffer = ""
        self._pending_cr = False  # the last chunk ended in "\r": a "\n" starting the next belongs to it
        self._event = ""
        self._data: List[str] = []
        self._id: Optional[str] = None
        self.last_event_id: Optional[str] = None
        self.retry_ms: Optional[int] = None

    def feed(self, chunk: bytes) -> List[Event]:
        """The events that ``chunk`` completes, in order."""
        text = self._decoder.decode(chunk)
        if not text:
            return []  # the chunk ended inside a character
        if self._pending_cr and text.startswith("\n"):
            text = text[1:]
        self._pending_cr = text.endswith("\r")
        self._buffer += text
        lines = self._buffer.replace("\r\n", "\n").replace("\r", "\n").split("\n")
        self._buffer = lines.pop()  # the unfinished last line ("" when the chunk ended a line)
        events = []
        for line in lines:
            event = self._line(line)
            if event is not None:
                events.append(event)
        return events

    def _line(self, line: str) -> Optional[Event]:
        if line == "":
            return self._dispatch()
        if line.startswith(":"):
            return None
        name, _, value = line.partition(":")
        if value.startswith(" "):
            value = value[1:]
        if name == "event":
            self._event = value
        elif name == "data":
            self._data.append(value)
        elif name == "id" and "\0" not in value:
            self._id = value
        elif name == "retry" and value.isdigit():
            self.retry_ms = int(value)
        return None

    def _dispatch(self) -> Optional[Event]:
        if self._id is not None:
            self.last_event_id = self._id
        event = None
        if self._data:
            event = Event(event=self._event or "message", data="\n".join(self._data), id=self.last_event_id)
        self._event, self._data, self._id = "", [], None
        return event
