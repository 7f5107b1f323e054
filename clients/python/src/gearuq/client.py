"""The HTTP client of the gearuq job service."""

from __future__ import annotations

from typing import Any, Dict, Iterator, Mapping, Optional, Tuple, Union

import requests

from .errors import error_from_response
from .job import Job
from .types import Health, JobStatus, Preset

__version__ = "0.1.0"

# Most jobs the service returns per page.
_MAX_PAGE = 500

Timeout = Union[float, Tuple[float, float]]


class Client:
    """A connection to a gearuq service.

    ``url`` is the service's base URL (``http://127.0.0.1:8080``). With a ``token``, every request carries
    ``Authorization: Bearer <token>``. ``timeout`` is the default of each request, in seconds (the event
    stream of :meth:`Job.wait` has its own). Pass a ``session`` to reuse or configure one (proxies, TLS).
    """

    def __init__(
        self,
        url: str,
        token: Optional[str] = None,
        *,
        timeout: Timeout = 30.0,
        session: Optional[requests.Session] = None,
    ) -> None:
        self.url = url.rstrip("/")
        self.token = token
        self.timeout = timeout
        self.session = session or requests.Session()

    def __repr__(self) -> str:
        return f"Client({self.url!r})"

    def _request(
        self,
        method: str,
        path: str,
        *,
        params: Optional[Mapping[str, Any]] = None,
        json: Any = None,
        headers: Optional[Mapping[str, str]] = None,
        stream: bool = False,
        timeout: Optional[Timeout] = None,
    ) -> requests.Response:
        """Sends one request to the service; every request of the client goes through here.

        Adds the token and the client's name, and turns any non-2xx answer into a :class:`GearuqError`.
        """
        sent: Dict[str, str] = {"User-Agent": f"gearuq-python/{__version__}", "Accept": "application/json"}
        if self.token is not None:
            sent["Authorization"] = f"Bearer {self.token}"
        sent.update(headers or {})
        response = self.session.request(
            method,
            self.url + path,
            params=params,
            json=json,
            headers=sent,
            stream=stream,
            timeout=self.timeout if timeout is None else timeout,
        )
        if not response.ok:
            try:
                raise error_from_response(response)
            finally:
                response.close()
        return response

    def submit(self, spec: Mapping[str, Any], idempotency_key: Optional[str] = None) -> Job:
        """Submits a job spec (a dict shaped like :class:`gearuq.types.JobSpec`); returns the queued job.

        The service fills in defaults, and the returned job's ``spec`` is the normalised one. With an
        ``idempotency_key`` a retried submission with the same body returns the same job rather than a
        second one. Raises :class:`gearuq.InvalidSpec` (``.errors`` lists each field's problem) when the
        spec is refused, :class:`gearuq.TooManyRequests` when the queue is full.
        """
        headers = {} if idempotency_key is None else {"Idempotency-Key": idempotency_key}
        return Job.from_json(self._request("POST", "/v1/jobs", json=dict(spec), headers=headers).json(), self)

    def job(self, id: str) -> Job:
        """The job with this id; raises :class:`gearuq.NotFound` when there is none."""
        return Job.from_json(self._request("GET", f"/v1/jobs/{id}").json(), self)

    def list(
        self, limit: Optional[int] = None, *, status: Optional[JobStatus] = None, page_size: int = 50
    ) -> Iterator[Job]:
        """Yields jobs newest first, at most ``limit`` (None: all), only of ``status`` when given.

        Pages of ``page_size`` jobs (1 to 500) are fetched as the iteration needs them, following the
        service's cursor, so ``next(client.list())`` costs one small request.
        """
        page_size = max(1, min(page_size, _MAX_PAGE))
        left = limit
        cursor: Optional[str] = None
        while left is None or left > 0:
            params: Dict[str, Any] = {"limit": page_size if left is None else min(page_size, left)}
            if cursor is not None:
                params["cursor"] = cursor
            if status is not None:
                params["status"] = status
            page = self._request("GET", "/v1/jobs", params=params).json()
            for data in page["jobs"]:
                yield Job.from_json(data, self)
            if left is not None:
                left -= len(page["jobs"])
            cursor = page.get("next")
            if not cursor:
                return

    def preset(self, name: str = "guerine2015") -> Preset:
        """A preset's every model value (with unit and description) and its default time grid."""
        return self._request("GET", f"/v1/presets/{name}").json()

    def health(self) -> Health:
        """``{"status": "ok"}`` when the service and its database answer; else a :class:`GearuqError`."""
        return self._request("GET", "/healthz").json()
