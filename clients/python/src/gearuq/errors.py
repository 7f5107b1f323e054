"""Errors of the gearuq client: one :class:`GearuqError` per RFC 9457 problem the service answers.

The service answers every failure as ``application/problem+json`` with ``type``
(``urn:gearuq:problem:<kind>``), ``title``, ``status``, ``detail`` and, for a refused request, ``errors``
(a list of ``{"path", "message"}``). :func:`error_from_response` turns such a response into the subclass
that names its kind, so callers can ``except gearuq.InvalidSpec`` rather than test status codes.
"""

from __future__ import annotations

from typing import Any, Dict, List, Optional, Type, cast

import requests

from .types import FieldError


class GearuqError(Exception):
    """A request the service refused or failed: the fields of its problem document."""

    def __init__(
        self,
        status: int,
        title: str,
        detail: str,
        type: str = "about:blank",
        errors: Optional[List[FieldError]] = None,
        retry_after: Optional[float] = None,
    ) -> None:
        self.status = status
        self.title = title
        self.detail = detail
        self.type = type
        self.errors: List[FieldError] = list(errors or [])
        self.retry_after = retry_after
        super().__init__(self._message())

    @property
    def kind(self) -> str:
        """The last part of ``type`` (``invalid-spec`` for ``urn:gearuq:problem:invalid-spec``)."""
        return self.type.rsplit(":", 1)[-1]

    def _message(self) -> str:
        text = f"{self.status} {self.title}: {self.detail}"
        for e in self.errors:
            text += f"\n  {e.get('path') or '(document)'}: {e.get('message')}"
        return text


class BadRequest(GearuqError):
    """400: a malformed request (a bad query parameter or header); ``errors`` names it."""


class Unauthorized(GearuqError):
    """401: no token, or a token the service does not accept."""


class Forbidden(GearuqError):
    """403: the token is valid but may not do this."""


class NotFound(GearuqError):
    """404: no job (or route) by that name."""


class ResultNotReady(GearuqError):
    """409: the job has not succeeded (yet, or ever), so it has no result."""


class InvalidSpec(GearuqError):
    """422: the job spec was refused; ``errors`` lists every problem with its JSON path."""


class IdempotencyKeyReused(GearuqError):
    """422: the Idempotency-Key was already used with a different body."""


class PayloadTooLarge(GearuqError):
    """413: the body exceeds the service's limit."""


class TooManyRequests(GearuqError):
    """429: the queue is full; retry after ``retry_after`` seconds."""


class ServiceUnavailable(GearuqError):
    """503: the service is stopping or its database does not answer; retry after ``retry_after`` seconds."""


# The problem kind decides first (two kinds share 422); the status is the fallback for kinds this client
# does not know, such as ones a proxy or a newer service answers.
_BY_KIND: Dict[str, Type[GearuqError]] = {
    "invalid-spec": InvalidSpec,
    "idempotency-key-reused": IdempotencyKeyReused,
}
_BY_STATUS: Dict[int, Type[GearuqError]] = {
    400: BadRequest,
    401: Unauthorized,
    403: Forbidden,
    404: NotFound,
    409: ResultNotReady,
    413: PayloadTooLarge,
    429: TooManyRequests,
    503: ServiceUnavailable,
}


def _retry_after(response: requests.Response) -> Optional[float]:
    value = response.headers.get("Retry-After")
    if value is None:
        return None
    try:
        return float(value)
    except ValueError:
        return None  # an HTTP date: rare, and the service never sends one


def error_from_response(response: requests.Response) -> GearuqError:
    """The :class:`GearuqError` subclass for a non-2xx response, read from its problem document.

    A body that is not a problem document (say, a proxy's HTML page) still gives an error with the status,
    the reason phrase as title and the start of the body as detail.
    """
    problem: Dict[str, Any] = {}
    try:
        body = response.json()
        if isinstance(body, dict):
            problem = body
    except ValueError:
        pass
    status = response.status_code
    kind_uri = str(problem.get("type") or "about:blank")
    cls = _BY_KIND.get(kind_uri.rsplit(":", 1)[-1]) or _BY_STATUS.get(status, GearuqError)
    return cls(
        status=status,
        title=str(problem.get("title") or response.reason or "HTTP error"),
        detail=str(problem.get("detail") or response.text[:500]),
        type=kind_uri,
        errors=cast(List[FieldError], [e for e in problem.get("errors") or [] if isinstance(e, dict)]),
        retry_after=_retry_after(response),
    )
