"""The client's types against the OpenAPI document, so the two cannot drift.

Every TypedDict of :mod:`gearuq.types` is compared with its schema in ``openapi/openapi.json``: the same
property names, the same required ones (for what the service answers; spec types may require fewer, since
the service fills in defaults), and the same JSON type for each property, down to array items and the
schema a ``$ref`` names. The client's dataclasses have the fields of their TypedDicts. Every schema of the
document must be covered, so a new one fails here until the client knows it. Schemas the document inlines
(an uncertain parameter and its distribution, one variant per group of parameters inside ``JobSpec``) are
named by where they sit, and each inline variant is checked against its TypedDict too. The last tests check
the live service: that it serves this very document, and answers with exactly these keys.
"""

from __future__ import annotations

import dataclasses
import json
import typing
from typing import Any, Dict, List, Literal, Union

import pytest
import requests
from conftest import REPO

import gearuq.types as T
from gearuq import Job, Result, Series, SolverOutput

DOCUMENT = json.loads((REPO / "openapi" / "openapi.json").read_text())
SCHEMAS: Dict[str, Any] = DOCUMENT["components"]["schemas"]

# What the service answers: required keys exactly the schema's.
RESPONSES = {
    T.JobData: "Job",
    T.JobList: "JobList",
    T.JobEvent: "JobEvent",
    T.JobResult: "JobResult",
    T.SolverResult: "SolverResult",
    T.ElementResult: "ElementResult",
    T.AdaptiveResult: "AdaptiveResult",
    T.StabilityResult: "StabilityResult",
    T.StabilityCheck: "StabilityCheck",
    T.SensitivityResult: "SensitivityResult",
    T.FieldError: "FieldError",
    T.Problem: "Problem",
    T.Health: "Health",
    T.Preset: "Preset",
    T.PresetParameter: "PresetParameter",
    T.SweepResult: "SweepResult",
    T.Resonance: "Resonance",
}
# What a client submits: the service fills in defaults, so the client may require fewer keys.
SPECS = {
    T.JobSpec: "JobSpec",
    T.TimeSpec: "TimeSpec",
    T.QuantitySpec: "QuantitySpec",
    T.WindowSpec: "WindowSpec",
    T.SweepSpec: "SweepSpec",
}
# Tagged unions (serde's internally tagged enums, oneOf in the document): the tag, and a TypedDict per variant.
TAGGED = {
    "SolverSpec": ("method", [T.PcSolver, T.McSolver, T.CollocationSolver, T.AdaptiveSolver, T.StabilitySolver]),
}
# String enums, as Literal types.
ENUMS = {
    "JobStatus": T.JobStatus,
    "StabilityScheme": T.StabilityScheme,
    "SweepSpacing": T.SweepSpacing,
    "SamplingSpec": T.SamplingSpec,
}
NAME_OF = {**RESPONSES, **SPECS}

# Schemas inlined in others, named by their place: `[]` is an array's items. JobSpec.uncertain's items are a
# oneOf with one variant per group of parameters (the groups differ only in the ranges of the values).
UNCERTAIN = "JobSpec.uncertain[]"
DISTRIBUTION = "JobSpec.uncertain[].distribution"
INLINE = {T.ModelSpec: "JobSpec.model", T.UncertainSpec: UNCERTAIN}
INLINE_TAGGED = {
    DISTRIBUTION: (
        "kind",
        [
            T.NormalDistribution,
            T.UniformDistribution,
            T.LognormalDistribution,
            T.TruncatedNormalDistribution,
            T.BetaDistribution,
            T.GammaDistribution,
            T.TriangularDistribution,
        ],
    )
}


def is_typeddict(tp: Any) -> bool:
    return isinstance(tp, type) and issubclass(tp, dict) and hasattr(tp, "__total__")


def schema_name(tp: Any) -> str:
    """The schema a TypedDict (or a union of tagged variants) stands for."""
    if tp in NAME_OF:
        return NAME_OF[tp]
    if tp in INLINE:
        return INLINE[tp]
    for name, (_, variants) in {**TAGGED, **INLINE_TAGGED}.items():
        if tp in variants or set(typing.get_args(tp)) == set(variants):
            return name
    raise AssertionError(f"{tp} stands for no schema")


def python_kinds(tp: Any) -> set:
    """The JSON types a Python annotation allows, as strings like ``array<number>`` or ``object:Job``."""
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if tp is type(None):
        return {"null"}
    if origin is Union:
        members = [a for a in args if a is not type(None)]
        if members and all(is_typeddict(a) for a in members) and len(members) > 1:
            kinds = {f"object:{schema_name(tp if type(None) not in args else Union[tuple(members)])}"}
        else:
            kinds = set().union(*(python_kinds(a) for a in members))
        return kinds | ({"null"} if type(None) in args else set())
    if origin is Literal:
        return {f"enum{sorted(args)}"}
    if origin in (list, List):
        return {f"array<{'|'.join(sorted(python_kinds(args[0])))}>"}
    if origin in (dict, Dict):
        return {"object"}
    if is_typeddict(tp):
        return {f"object:{schema_name(tp)}"}
    return {{str: "string", float: "number", int: "integer", bool: "boolean"}[tp]}


def is_inline_object(prop: dict) -> bool:
    """An object schema written out in place (with properties), or a oneOf of such: no name but its place."""
    if "oneOf" in prop:
        return all(is_inline_object(p) for p in prop["oneOf"])
    return prop.get("type") == "object" and "properties" in prop


def schema_kinds(prop: dict, where: str) -> set:
    """The JSON types a schema property at ``where`` allows, in the notation of :func:`python_kinds`."""
    if "$ref" in prop:
        name = prop["$ref"].rsplit("/", 1)[-1]
        target = SCHEMAS[name]
        return {f"enum{sorted(target['enum'])}"} if "enum" in target else {f"object:{name}"}
    if is_inline_object(prop):
        return {f"object:{where}"}
    if "oneOf" in prop:
        return set().union(*(schema_kinds(p, where) for p in prop["oneOf"]))
    if "enum" in prop:
        return {f"enum{sorted(prop['enum'])}"}
    types = prop["type"] if isinstance(prop["type"], list) else [prop["type"]]
    kinds = set()
    for t in types:
        if t == "array":
            kinds.add(f"array<{'|'.join(sorted(schema_kinds(prop['items'], where + '[]')))}>")
        else:
            kinds.add(t)
    return kinds


def assert_matches(tp: Any, schema: dict, exact_required: bool, where: str) -> None:
    hints = typing.get_type_hints(tp)
    properties = schema["properties"]
    assert set(hints) == set(properties), f"{tp.__name__}: keys differ from the schema's"
    required = set(schema.get("required", []))
    if exact_required:
        assert set(tp.__required_keys__) == required, f"{tp.__name__}: required keys differ"
    else:
        assert set(tp.__required_keys__) <= required, f"{tp.__name__}: requires a key the schema does not"
    for key, annotation in hints.items():
        assert python_kinds(annotation) == schema_kinds(properties[key], f"{where}.{key}"), f"{tp.__name__}.{key}"


def assert_tagged(tag: str, variants: list, schemas: list, where: str) -> None:
    """One TypedDict per value of the tag, each matching the schema of its variant."""
    by_tag = {typing.get_args(typing.get_type_hints(v)[tag])[0]: v for v in variants}
    by_value = {s["properties"][tag]["enum"][0]: s for s in schemas}
    assert set(by_tag) == set(by_value), f"{where}: variants differ"
    for value, schema in by_value.items():
        assert_matches(by_tag[value], schema, exact_required=False, where=where)
        assert tag in by_tag[value].__required_keys__


@pytest.mark.parametrize("tp", list(RESPONSES), ids=lambda t: t.__name__)
def test_response_types_equal_their_schemas(tp: Any) -> None:
    assert_matches(tp, SCHEMAS[RESPONSES[tp]], exact_required=True, where=RESPONSES[tp])


@pytest.mark.parametrize("tp", list(SPECS), ids=lambda t: t.__name__)
def test_spec_types_equal_their_schemas(tp: Any) -> None:
    assert_matches(tp, SCHEMAS[SPECS[tp]], exact_required=False, where=SPECS[tp])


@pytest.mark.parametrize("name", list(TAGGED))
def test_tagged_unions_have_a_type_per_variant(name: str) -> None:
    tag, variants = TAGGED[name]
    assert_tagged(tag, variants, SCHEMAS[name]["oneOf"], where=name)
    union = getattr(T, name)
    assert set(typing.get_args(union)) == set(variants)


def test_model_spec_matches_its_inline_schema() -> None:
    assert_matches(T.ModelSpec, SCHEMAS["JobSpec"]["properties"]["model"], exact_required=False, where="JobSpec.model")


def test_uncertain_spec_matches_every_inline_variant() -> None:
    """Each per-parameter-group variant of JobSpec.uncertain's items is an UncertainSpec, the parameter
    names of all groups together are UncertainParameter's, and each group's distribution is DistributionSpec."""
    variants = SCHEMAS["JobSpec"]["properties"]["uncertain"]["items"]["oneOf"]
    assert len(variants) > 1
    names: List[str] = []
    for variant in variants:
        group = variant["properties"]["parameter"]["enum"]
        names += group
        # The parameter's kind is this group's enum; everything else is what UncertainSpec says.
        hints = typing.get_type_hints(T.UncertainSpec)
        assert set(hints) == set(variant["properties"])
        assert set(T.UncertainSpec.__required_keys__) == set(variant["required"])
        assert schema_kinds(variant["properties"]["distribution"], DISTRIBUTION) == python_kinds(hints["distribution"])
        tag, distributions = INLINE_TAGGED[DISTRIBUTION]
        assert_tagged(tag, distributions, variant["properties"]["distribution"]["oneOf"], where=DISTRIBUTION)
    assert len(names) == len(set(names)), "a parameter in two groups"
    assert set(names) == set(typing.get_args(T.UncertainParameter))
    assert set(typing.get_args(T.DistributionSpec)) == set(INLINE_TAGGED[DISTRIBUTION][1])


@pytest.mark.parametrize("name", list(ENUMS))
def test_enums_have_the_same_values(name: str) -> None:
    assert set(typing.get_args(ENUMS[name])) == set(SCHEMAS[name]["enum"])


def test_every_schema_is_covered() -> None:
    covered = set(RESPONSES.values()) | set(SPECS.values()) | set(TAGGED) | set(ENUMS)
    assert covered == set(SCHEMAS)
    assert set(T.TERMINAL_STATUSES) < set(SCHEMAS["JobStatus"]["enum"])


@pytest.mark.parametrize(
    "cls, typed", [(Job, T.JobData), (Result, T.JobResult), (SolverOutput, T.SolverResult), (Series, T.SeriesResult)]
)
def test_dataclasses_have_the_fields_of_their_types(cls: type, typed: Any) -> None:
    names = {f.name for f in dataclasses.fields(cls) if not f.name.startswith("_")}
    assert names == set(typing.get_type_hints(typed))


def test_the_service_serves_this_document(service: str) -> None:
    assert requests.get(f"{service}/openapi.json", timeout=10).json() == DOCUMENT


def assert_keys(data: dict, tp: Any) -> None:
    assert set(tp.__required_keys__) <= set(data) <= set(typing.get_type_hints(tp)), tp.__name__


def test_the_service_answers_with_these_keys(service: str, quick_job: Job) -> None:
    job = requests.get(f"{service}/v1/jobs/{quick_job.id}", timeout=10).json()
    assert set(job) == set(typing.get_type_hints(T.JobData))  # null fields are sent too
    result = requests.get(f"{service}/v1/jobs/{quick_job.id}/result", timeout=10).json()
    assert_keys(result, T.JobResult)
    for solver in result["solvers"]:
        assert_keys(solver, T.SolverResult)
        for series in solver["series"].values():
            assert_keys(series, T.SeriesResult)
    # SeriesResult has no schema of its own (series is a free-form object there): Monte Carlo shows all of it.
    assert set(result["solvers"][2]["series"]["x1"]) == set(typing.get_type_hints(T.SeriesResult))
    page = requests.get(f"{service}/v1/jobs", params={"limit": 1}, timeout=10).json()
    assert_keys(page, T.JobList)
