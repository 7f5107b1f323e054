"""gearuq: a Python client of the gearuq job service (uncertainty propagation through spur gear dynamics).

Submit a job spec, follow it, and get its result as numpy arrays::

    import json
    from gearuq import Client

    client = Client("http://127.0.0.1:8080")                # token="..." when the service wants one
    job = client.submit(json.load(open("examples/quick.json")))
    job.wait()                                               # a progress bar on stderr until it ends
    res = job.result(outputs=["x1"])
    res.t, res["pc-4"]["x1"].mean, res["pc-4"]["x1"].std     # float64 arrays of one length
    res.to_xarray(), res.to_pandas()                         # with xarray / pandas installed

Errors are :class:`GearuqError` subclasses read from the service's RFC 9457 problem documents
(:class:`InvalidSpec` carries each field's path and message). The JSON shapes are typed in
:mod:`gearuq.types`.
"""

from .client import Client, __version__
from .errors import (
    BadRequest,
    Forbidden,
    GearuqError,
    IdempotencyKeyReused,
    InvalidSpec,
    NotFound,
    PayloadTooLarge,
    ResultNotReady,
    ServiceUnavailable,
    TooManyRequests,
    Unauthorized,
)
from .job import Job
from .result import Result, Series, SolverOutput, Sweep, SweepStatistics

__all__ = [
    "BadRequest",
    "Client",
    "Forbidden",
    "GearuqError",
    "IdempotencyKeyReused",
    "InvalidSpec",
    "Job",
    "NotFound",
    "PayloadTooLarge",
    "Result",
    "ResultNotReady",
    "Series",
    "ServiceUnavailable",
    "SolverOutput",
    "Sweep",
    "SweepStatistics",
    "TooManyRequests",
    "Unauthorized",
    "__version__",
]
