"""Schemathesis hooks for scripts/fuzz-openapi.sh.

The OpenAPI document states every rule of a single field, so a schema-valid spec breaks no such rule. A few
rules join fields, and no JSON Schema can state them: a normal's mean +/- 5 std inside the parameter's domain,
uniform low < high, each uncertain parameter, solver label and quantity label once, a quantity's statistic
as its output needs one, a window inside the run and not empty, a triangular's mode in
[low, high], a truncated normal keeping enough probability, a correlation matrix's shape, unit diagonal,
symmetry and positive definiteness, sensitivity without correlation, stability without correlation, an mc design's
replicates dividing its samples (and neither with sensitivity), and the job-size limits over the
grid and the solvers (steps, sample-steps, Galerkin size, collocation runs, the adaptive initial partition).
A schema-valid spec may still break one of those, and the service rightly answers 422.

So a rejection of schema-valid data is forgiven here only when *every* problem the 422 lists is one of those
cross-field rules, recognised by its message. Any other problem (a per-field rule the document does not
state) still fails the run, and a message the validator rewrites so that it no longer matches fails it too:
the list below errs towards failing, never towards silence.

Likewise `outputs=` naming a coordinate the job did not compute depends on the job, not on the request.
"""

import itertools
import json
import os
import re

import schemathesis
from schemathesis.openapi.checks import RejectedPositiveData

# (path pattern, message pattern) of each cross-field rule of src/jobs/validate/.
CROSS_FIELD = [
    (r"uncertain\[\d+\]\.distribution", r"must stay in \w+'s domain"),
    (r"uncertain\[\d+\]\.distribution\.high", r"must be greater than low"),
    (r"uncertain\[\d+\]\.parameter", r"is listed twice$"),
    (r"solvers\[\d+\]\.label", r"is used by another solver$"),
    (r"time", r"steps exceed the limit of \d+ \(max_steps\)$"),
    (r"solvers", r"sample-steps, over the limit of \d+ \(max_sample_steps\)$"),
    (r"solvers\[\d+\]\.order", r"over the limit of \d+ \(max_galerkin_size\)$"),
    (r"solvers\[\d+\]\.nodes", r"over the limit of \d+ \(max_collocation_runs\)$"),
    (r"solvers\[\d+\]\.method", r"needs \d+ runs to start, over the limit of \d+ \(max_collocation_runs\)$"),
    (r"solvers\[\d+\]\.max_runs", r"must be at least \d+: the initial partition in \d+ germs needs that many runs$"),
    (r"uncertain\[\d+\]\.distribution\.mode", r"must be in \[low, high\]"),
    (r"uncertain\[\d+\]\.distribution", r"of the parent normal's probability; at least"),
    (r"sensitivity", r"^Sobol indices need independent inputs"),
    (r"solvers\[\d+\]\.method", r"which a correlation does not define"),
    (r"solvers\[\d+\]\.samples", r"^with sensitivity, .* over the limit of \d+ \(max_sample_steps\)$"),
    (r"correlation(\[\d+\]\[\d+\])?", r"one row and column per uncertain parameter|a unit diagonal$|is symmetric$|is not positive definite"),
    (r"quantities\[\d+\]\.label", r"is the label of another quantity$"),
    (r"quantities\[\d+\]\.statistic", r"is required for a series output$|takes no statistic$"),
    (r"quantities\[\d+\]\.window\.to_period", r"must be at most the run's \d+ mesh periods; got \d+$"),
    (r"quantities\[\d+\]\.window", r"is empty: from_period \d+ must be below to_period \d+$"),
    # The sweep: its parameter against the uncertain ones and the model's table (the schema leaves it a plain
    # string), its values against that parameter's domain, and what a sweep cannot be combined with.
    (r"sweep\.parameter", r"^unknown model parameter|is uncertain; a sweep's parameter must be deterministic$"),
    (r"sweep", r"^give either values or from, to and points, not both$|^give values, or from, to and points$"),
    (r"sweep", r"^the sweep reaches "),
    (r"sweep\.(from|to|points)", r"^is required$"),
    (r"sweep\.to", r"^must differ from from$"),
    (r"sweep\.(from|to)", r"^must be greater than 0 with log spacing"),
    (r"sweep\.values\[\d+\]", r"."),
    (r"solvers\[\d+\]\.method", r"^a sweep keeps QoI statistics"),
    (r"sensitivity", r"^is not available in a sweep$"),
    (r"outputs", r"^a sweep reports quantities, not series"),
    # Monte Carlo designs: replicates that divide the samples, only with a design, no design with sensitivity, and
    # Sobol points for at most 16 germs.
    (r"solvers\[\d+\]\.(samples|replicates)", r"runs in equal replicates$"),
    (r"solvers\[\d+\]\.replicates", r"^applies to lhs and sobol sampling only"),
    (r"solvers\[\d+\]\.sampling", r"^Sobol indices come from pick-freeze|^sobol points are defined here for at most"),
    # The backlash mesh: its clearance only with its contact model, and the solvers that need the linear mesh.
    (r"model\.backlash", r"^applies only with model\.mesh_contact = \"backlash\"$"),
    (r"solvers\[\d+\]\.method", r"with model\.mesh_contact = \"backlash\" use mc, collocation or adaptive$"),
]

# Depends on the job's result, not on the request.
NOT_COMPUTED = (r"outputs", r"was not computed by this job")


def _matches(error, rule):
    path, message = rule
    return re.fullmatch(path, error.get("path", "")) is not None and re.search(message, error.get("message", ""))


def _problems(response):
    try:
        body = response.json()
    except Exception:
        return None
    if not isinstance(body, dict) or not isinstance(body.get("errors"), list) or not body["errors"]:
        return None
    return body["errors"]


@schemathesis.hook
def filter_failure(ctx, failure, case, response):
    """Keep a failure unless it is a rejection that only cross-field (or job-dependent) rules explain."""
    if response is None or not isinstance(failure, RejectedPositiveData):
        return True
    errors = _problems(response)
    if errors is None:
        return True
    method, path = case.operation.method.upper(), case.operation.path
    keep = True
    if method == "POST" and path == "/v1/jobs" and response.status_code == 422:
        keep = not all(any(_matches(e, rule) for rule in CROSS_FIELD) for e in errors)
    elif path.startswith("/v1/jobs/{id}/result") and response.status_code == 400:
        keep = not all(_matches(e, NOT_COMPUTED) for e in errors)
    if not keep and os.environ.get("FUZZ_DROPPED"):
        # What the cross-field rules refused, one JSON line per response, to see what the schema lets through.
        with open(os.environ["FUZZ_DROPPED"], "a") as log:
            log.write(json.dumps(errors) + "\n")
    return keep


_keys = itertools.count()


@schemathesis.hook
def before_call(ctx, case, **kwargs):
    """Make each generated Idempotency-Key unique to its request.

    Reusing a key with another body is a documented 422 that depends on what was sent before, not on the
    request: a suffix (still visible ASCII, still at most 255 characters) keeps the generated key's shape.
    """
    headers = case.headers or {}
    for name in [n for n in headers if n.lower() == "idempotency-key"]:
        if isinstance(headers[name], str) and headers[name]:
            suffix = f"-{next(_keys)}"
            headers[name] = headers[name][: 255 - len(suffix)] + suffix
