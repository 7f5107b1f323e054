"""A job of the service: its state, and following it to the end over server-sent events."""

from __future__ import annotations

import json
import re
import time
from dataclasses import dataclass, field, fields
from datetime import datetime
from typing import TYPE_CHECKING, Any, Dict, Iterator, Mapping, Optional, Sequence, Union

import requests

from .progress import progress_bar
from .result import Result
from .sse import SSEParser
from .types import TERMINAL_STATUSES, JobData, JobEvent, JobSpec, JobStatus

if TYPE_CHECKING:
    from .client import Client

# The service sends a keep-alive comment every 15 s on an idle stream, so a read this long without a byte
# means the connection is gone.
_STREAM_READ_TIMEOUT = 60.0
# Reconnections of `wait` in a row without an event before it gives up.
_MAX_RECONNECTS = 5


def _parse_time(value: Optional[str]) -> Optional[datetime]:
    """An RFC 3339 time (``2026-01-02T03:04:05.123Z``) as an aware datetime; Python 3.9's parser wants
    ``+00:00`` for ``Z`` and at most 6 fraction digits."""
    if value is None:
        return None
    text = re.sub(r"(\.\d{6})\d+", r"\1", value.replace("Z", "+00:00").replace("z", "+00:00"))
    return datetime.fromisoformat(text)


class _Deadline:
    def __init__(self, timeout: Optional[float]) -> None:
        self.end = None if timeout is None else time.monotonic() + timeout

    def remaining(self) -> Optional[float]:
        return None if self.end is None else max(0.0, self.end - time.monotonic())

    def passed(self) -> bool:
        return self.end is not None and time.monotonic() >= self.end


@dataclass(eq=False)
class Job:
    """A job: the fields of the API's ``Job`` (times as datetimes), and what can be done with it.

    Get one from :meth:`Client.submit`, :meth:`Client.job` or :meth:`Client.list`; its fields are as of the
    last answer the service gave, so call :meth:`refresh` (or :meth:`wait`) to see it move.
    """

    id: str
    status: JobStatus
    progress: float
    attempts: int
    max_attempts: int
    cancel_requested: bool
    created_at: datetime
    spec: JobSpec = field(repr=False)
    name: Optional[str] = None
    started_at: Optional[datetime] = None
    finished_at: Optional[datetime] = None
    error: Optional[str] = None
    _client: Optional["Client"] = field(default=None, repr=False)

    @classmethod
    def from_json(cls, data: JobData, client: Optional["Client"] = None) -> "Job":
        """The job a JSON ``Job`` document describes, bound to ``client`` for its methods."""
        return cls(**cls._values(data), _client=client)

    @classmethod
    def _values(cls, data: Mapping[str, Any]) -> Dict[str, Any]:
        """The fields ``data`` gives, times parsed; keys this client does not know (a newer service) are left."""
        names = {f.name for f in fields(cls)} - {"_client"}
        return {k: _parse_time(v) if k.endswith("_at") else v for k, v in data.items() if k in names}

    def _update(self, data: Mapping[str, Any]) -> None:
        for key, value in self._values(data).items():
            setattr(self, key, value)

    @property
    def client(self) -> "Client":
        """The client this job talks through."""
        if self._client is None:
            raise RuntimeError("this Job is not bound to a Client")
        return self._client

    @property
    def done(self) -> bool:
        """Whether the job has ended (succeeded, failed or cancelled)."""
        return self.status in TERMINAL_STATUSES

    def refresh(self) -> "Job":
        """Reads the job again from the service; returns itself."""
        self._update(self.client._request("GET", f"/v1/jobs/{self.id}").json())
        return self

    def cancel(self) -> "Job":
        """Asks the service to cancel: a queued job ends at once, a running one at its next check.

        Returns itself as the service answered (``cancel_requested`` set for a running job);
        :meth:`wait` then ends with ``status == "cancelled"``. Cancelling an ended job changes nothing.
        """
        self._update(self.client._request("POST", f"/v1/jobs/{self.id}/cancel").json())
        return self

    def delete(self) -> None:
        """Deletes the job with its result; a queued or running one is stopped first and stores nothing.

        Afterwards every request about the job, a second ``delete`` included, raises :class:`NotFound`.
        """
        self.client._request("DELETE", f"/v1/jobs/{self.id}")

    def events(self, timeout: Optional[float] = None) -> Iterator[JobEvent]:
        """Follows ``GET /v1/jobs/{id}/events``: yields each ``status`` and ``progress`` event's data.

        The job's ``status``, ``progress`` and ``error`` follow the events. The stream ends after the event
        of a final status, or early when the service stops; it raises :class:`TimeoutError` once
        ``timeout`` seconds have passed.
        """
        deadline = _Deadline(timeout)
        yield from self._follow(deadline)

    def _follow(self, deadline: "_Deadline") -> Iterator[JobEvent]:
        remaining = deadline.remaining()
        read = _STREAM_READ_TIMEOUT if remaining is None else min(_STREAM_READ_TIMEOUT, remaining + 0.1)
        path = f"/v1/jobs/{self.id}/events"
        headers = {"Accept": "text/event-stream"}
        try:
            with self.client._request("GET", path, headers=headers, stream=True, timeout=(10.0, read)) as response:
                parser = SSEParser()
                for chunk in response.iter_content(chunk_size=None):
                    for event in parser.feed(chunk):
                        if event.event in ("status", "progress"):
                            data: JobEvent = json.loads(event.data)
                            self._update(data)
                            yield data
                    if deadline.passed():
                        raise TimeoutError(f"job {self.id} is still {self.status} after the timeout")
        except (requests.ConnectionError, requests.Timeout) as e:
            if deadline.passed():
                raise TimeoutError(f"job {self.id} is still {self.status} after the timeout") from e
            raise

    def wait(self, progress: bool = True, timeout: Optional[float] = None) -> "Job":
        """Blocks until the job ends, following its event stream; returns itself, refreshed.

        With ``progress`` a bar shows how far it is on stderr (tqdm's when tqdm is installed, else a line
        of text); with ``progress=False`` nothing is printed. The stream is reopened if it drops (say, the
        service restarted). Raises :class:`TimeoutError` after ``timeout`` seconds (None waits for ever).
        A failed or cancelled job returns normally: check ``status`` (and ``error``).
        """
        deadline = _Deadline(timeout)
        desc = (self.name or f"job {self.id}")[:40]
        bar = progress_bar(progress, desc)
        try:
            bar.update(self.progress, self.status)
            failures = 0
            while not self.done:
                try:
                    for _ in self._follow(deadline):
                        failures = 0
                        bar.update(self.progress, self.status)
                except (requests.ConnectionError, requests.Timeout):
                    failures += 1
                    if failures > _MAX_RECONNECTS:
                        raise
                    time.sleep(min(0.25 * 2**failures, 5.0))
                    continue
                if deadline.passed():
                    raise TimeoutError(f"job {self.id} is still {self.status} after {timeout} s")
                if not self.done:
                    # The stream ended before the job did (the service is stopping): see where it is.
                    time.sleep(0.5)
                    self.refresh()
            self.refresh()  # the final times and error, which events do not carry
            bar.update(1.0 if self.status == "succeeded" else self.progress, self.status)
        finally:
            bar.close()
        return self

    def result(self, outputs: Optional[Union[str, Sequence[str]]] = None, max_points: Optional[int] = None) -> Result:
        """The result of a succeeded job as numpy arrays (see :class:`gearuq.Result`).

        ``outputs`` keeps some coordinates (``["x1", "y1"]`` or ``"x1,y1"``); ``max_points`` asks for at most
        that many time points (stride downsampling that keeps the first and last; ``t`` and every series
        the same points). Raises :class:`gearuq.ResultNotReady` when the job has not succeeded.
        """
        params = {}
        if outputs is not None:
            params["outputs"] = outputs if isinstance(outputs, str) else ",".join(outputs)
        if max_points is not None:
            params["max_points"] = str(max_points)
        return Result.from_json(self.client._request("GET", f"/v1/jobs/{self.id}/result", params=params).json())
