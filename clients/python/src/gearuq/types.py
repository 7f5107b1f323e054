"""The JSON shapes of the gearuq API as TypedDicts, named after the schemas of ``openapi/openapi.json``.

``tests/test_types.py`` checks every class here against that document (property names, which are
required, their JSON types), so the two cannot drift apart.

Spec types (:class:`JobSpec` and what it holds) describe what a submission may contain: the service fills
in defaults, so only the fields it insists on are required here (a solver's ``method`` and its size, a
distribution's parameters). A job's ``spec`` comes back normalised, with every field present.

Response types (:class:`JobData`, :class:`JobResult`, ...) are what the service answers; their required
keys are exactly the schema's. ``JobData`` is the schema ``Job`` (the name :class:`gearuq.Job` is taken by
the client's job object).
"""

from typing import Any, Dict, List, Literal, Optional, TypedDict, Union

JobStatus = Literal["queued", "running", "succeeded", "failed", "cancelled"]
"""Where a job is in its life; the last three are final."""

StabilityScheme = Literal["exact", "newmark"]
"""Which period map a stability scan uses."""

SweepSpacing = Literal["linear", "log"]
"""How a sweep's values are spaced between ``from`` and ``to``."""

SamplingSpec = Literal["random", "lhs", "sobol"]
"""How a Monte Carlo solver places its samples."""

TERMINAL_STATUSES = ("succeeded", "failed", "cancelled")
"""Statuses a job never leaves."""


# --- the job spec (what a client submits) ---------------------------------------------------------------


class TimeSpec(TypedDict, total=False):
    """The time grid: whole mesh periods, a whole number of steps in each."""

    mesh_periods: int
    steps_per_period: int


UncertainParameter = Literal[
    "density",
    "bearing_stiffness_x1",
    "bearing_stiffness_y1",
    "bearing_stiffness_x2",
    "bearing_stiffness_y2",
    "shaft_stiffness_1",
    "shaft_stiffness_2",
    "module",
    "width",
    "mesh_stiffness_mean",
    "wheel_radius",
    "motor_torque",
    "rayleigh_alpha",
    "rayleigh_beta",
    "pressure_angle_deg",
]
"""The API names of the parameters that may be uncertain (docs/MODEL.md)."""

Output = Literal[
    "x1", "y1", "x2", "y2", "theta11", "theta12", "theta21", "theta22", "dte", "mesh_force", "separated"
]
QuantityOutput = Literal[
    "x1", "y1", "x2", "y2", "theta11", "theta12", "theta21", "theta22", "dte", "mesh_force", "dynamic_factor", "contact_loss"
]
Statistic = Literal["rms", "peak_to_peak", "max", "min", "max_abs"]
"""The coordinates a job can report, in the order of Q."""

PresetName = Literal["guerine2015"]
"""The presets a spec can start from."""


class ModelSpec(TypedDict, total=False):
    """Overrides of a preset's values by API name (docs/MODEL.md has units and domains); any subset. Also the
    mesh's contact model: ``mesh_contact`` ``linear`` (the paper's, when left out) or ``backlash``, with the
    clearance ``backlash`` in m (1e-4 when left out; only with ``backlash``)."""

    mesh_contact: Literal["linear", "backlash"]
    backlash: float
    bearing_stiffness_x1: float
    bearing_stiffness_x2: float
    bearing_stiffness_y1: float
    bearing_stiffness_y2: float
    contact_ratio: float
    density: float
    mesh_stiffness_mean: float
    module: float
    motor_speed_rpm: float
    motor_torque: float
    pressure_angle_deg: float
    rayleigh_alpha: float
    rayleigh_beta: float
    shaft_stiffness_1: float
    shaft_stiffness_2: float
    teeth_pinion: int
    teeth_wheel: int
    wheel_radius: float
    width: float


class NormalDistribution(TypedDict):
    """A Gaussian distribution; mean +/- 5 std must stay inside the parameter's domain."""

    kind: Literal["normal"]
    mean: float
    std: float


class UniformDistribution(TypedDict):
    """A uniform distribution on [low, high], low < high."""

    kind: Literal["uniform"]
    low: float
    high: float


class LognormalDistribution(TypedDict):
    """A log-normal distribution, by the mean and std of the parameter itself."""

    kind: Literal["lognormal"]
    mean: float
    std: float


class TruncatedNormalDistribution(TypedDict):
    """A normal (the parent's mean and std) truncated to [low, high]."""

    kind: Literal["truncated_normal"]
    mean: float
    std: float
    low: float
    high: float


class BetaDistribution(TypedDict):
    """A beta distribution on [low, high]."""

    kind: Literal["beta"]
    alpha: float
    beta: float
    low: float
    high: float


class _GammaRequired(TypedDict):
    kind: Literal["gamma"]
    shape: float
    scale: float


class GammaDistribution(_GammaRequired, total=False):
    """A gamma distribution: low + scale g, g ~ Gamma(shape, 1); low is 0 when left out."""

    low: float


class TriangularDistribution(TypedDict):
    """A triangular distribution on [low, high] peaking at mode."""

    kind: Literal["triangular"]
    low: float
    mode: float
    high: float


DistributionSpec = Union[
    NormalDistribution,
    UniformDistribution,
    LognormalDistribution,
    TruncatedNormalDistribution,
    BetaDistribution,
    GammaDistribution,
    TriangularDistribution,
]
"""A distribution of an uncertain parameter, tagged by ``kind``."""


class UncertainSpec(TypedDict):
    """One uncertain parameter: its API name and its distribution, in its own units.

    The document has no schema of this name: it inlines one variant per group of parameters in
    ``JobSpec.uncertain`` (the groups differ only in the ranges their values may take, which a type does not
    express), and this one type stands for all of them.
    """

    parameter: UncertainParameter
    distribution: DistributionSpec


class _PcRequired(TypedDict):
    method: Literal["pc"]
    order: int


class PcSolver(_PcRequired, total=False):
    """Intrusive Galerkin polynomial chaos of some order."""

    label: str
    draws: int
    seed: int


class _McRequired(TypedDict):
    method: Literal["mc"]
    samples: int


class McSolver(_McRequired, total=False):
    """Monte Carlo with some samples (seed 0 unless given), on independent draws (``random``, the default), a
    Latin hypercube (``lhs``) or scrambled Sobol points (``sobol``); the designs run in ``replicates`` (16
    unless given) independent randomisations, whose spread gives the standard errors."""

    seed: int
    sampling: SamplingSpec
    replicates: int
    label: str
    sensitivity_runs: Optional[int]


class _CollocationRequired(TypedDict):
    method: Literal["collocation"]
    nodes: int


class CollocationSolver(_CollocationRequired, total=False):
    """Tensor Gauss collocation with some nodes per parameter."""

    label: str
    draws: int
    seed: int


class _AdaptiveRequired(TypedDict):
    method: Literal["adaptive"]


class AdaptiveSolver(_AdaptiveRequired, total=False):
    """Adaptive multi-element collocation to a relative L2 tolerance, within a run budget."""

    tolerance: float
    max_runs: int
    label: str
    draws: int
    seed: int


class _StabilityRequired(TypedDict):
    method: Literal["stability"]


class StabilitySolver(_StabilityRequired, total=False):
    """Floquet stability scan of each uncertain parameter (no series)."""

    points: int
    sigmas: float
    scheme: StabilityScheme
    label: str


SolverSpec = Union[PcSolver, McSolver, CollocationSolver, AdaptiveSolver, StabilitySolver]
"""A solver with its settings, tagged by ``method``."""


class WindowSpec(TypedDict):
    """A window of whole mesh periods, from_period to to_period."""

    from_period: int
    to_period: int


class _QuantityRequired(TypedDict):
    output: QuantityOutput


class QuantitySpec(_QuantityRequired, total=False):
    """A quantity of interest: a statistic of an output over a window, or dynamic_factor or contact_loss."""

    statistic: Statistic
    window: WindowSpec
    thresholds: List[float]
    label: str


class _SweepSpecRequired(TypedDict):
    parameter: str


_SweepValues = TypedDict(
    "_SweepValues",
    {
        "values": Optional[List[float]],
        "from": Optional[float],
        "to": Optional[float],
        "points": Optional[int],
        "spacing": Optional[SweepSpacing],
    },
    total=False,
)
# The values a sweep runs at: ``values``, or ``from``, ``to``, ``points`` and ``spacing`` (``from`` is a Python
# keyword, hence the functional form).


class SweepSpec(_SweepSpecRequired, _SweepValues):  # type: ignore[misc]
    """A sweep: the deterministic model parameter swept, and ``values`` or ``from``/``to``/``points``/``spacing``."""


class JobSpec(TypedDict, total=False):
    """A job spec: the gear (a preset and overrides), the uncertain parameters, the solvers, the outputs."""

    name: str
    preset: PresetName
    model: ModelSpec
    time: TimeSpec
    uncertain: List[UncertainSpec]
    solvers: List[SolverSpec]
    outputs: List[Output]
    quantities: List[QuantitySpec]
    probabilities: List[float]
    draws: int
    correlation: List[List[float]]
    sensitivity: bool
    sweep: Optional[SweepSpec]


# --- jobs and events -------------------------------------------------------------------------------------


class _JobDataRequired(TypedDict):
    id: str
    status: JobStatus
    progress: float
    attempts: int
    max_attempts: int
    cancel_requested: bool
    created_at: str
    spec: JobSpec


class JobData(_JobDataRequired, total=False):
    """A job as the service answers it (the schema ``Job``); times are RFC 3339 strings."""

    name: Optional[str]
    started_at: Optional[str]
    finished_at: Optional[str]
    error: Optional[str]


class _JobListRequired(TypedDict):
    jobs: List[JobData]


class JobList(_JobListRequired, total=False):
    """A page of jobs, newest first; ``next`` is the cursor of the next page (None on the last)."""

    next: Optional[str]
    next_url: Optional[str]


class _JobEventRequired(TypedDict):
    id: str
    status: JobStatus
    progress: float


class JobEvent(_JobEventRequired, total=False):
    """The data of a ``status`` or ``progress`` event of ``GET /v1/jobs/{id}/events``."""

    error: Optional[str]


# --- results ---------------------------------------------------------------------------------------------


class _SeriesResultRequired(TypedDict):
    mean: List[float]
    std: List[float]


class SeriesResult(_SeriesResultRequired, total=False):
    """Mean and std of one coordinate at every t (and their standard errors for Monte Carlo)."""

    mean_stderr: List[float]
    std_stderr: List[float]


class ElementResult(TypedDict):
    """One element of an adaptive partition."""

    bounds: List[List[float]]
    germ_bounds: List[List[float]]
    probability: float
    indicator: float
    excluded: bool


class AdaptiveResult(TypedDict):
    """The adaptive solver's bookkeeping."""

    converged: bool
    elements: int
    truncation: float
    tail_probability: float
    excluded_probability: float


class StabilityCheck(TypedDict):
    """A direct-integration check of a Floquet multiplier."""

    value: float
    multiplier: float
    newmark_multiplier: float
    integrated: float


class StabilityResult(TypedDict):
    """A Floquet stability map of one parameter."""

    parameter: str
    values: List[float]
    max_multiplier: List[float]
    unstable_intervals: List[List[float]]
    probability_unstable: float
    range: List[float]
    checks: List[StabilityCheck]


class _IndicesRequired(TypedDict):
    first_order: List[float]
    total: List[float]


class IndicesResult(_IndicesRequired, total=False):
    """The Sobol indices of one output, one per parameter; Monte Carlo adds 95 % intervals."""

    first_order_ci95: List[List[float]]
    total_ci95: List[List[float]]


class _SensitivityRequired(TypedDict):
    parameters: List[str]
    outputs: Dict[str, IndicesResult]


class SensitivityResult(_SensitivityRequired, total=False):
    """First-order and total Sobol indices of every output series (aggregated over the grid) and quantity."""

    quantities: Optional[Dict[str, IndicesResult]]


class SweepQuantity(TypedDict):
    """One quantity along a sweep: mean, std and quantiles at each point (None where the point diverged)."""

    mean: List[Optional[float]]
    std: List[Optional[float]]
    quantiles: Dict[str, List[Optional[float]]]


class Resonance(TypedDict):
    """Where harmonic ``harmonic`` of the mesh frequency meets natural frequency ``mode`` in a sweep."""

    value: float
    harmonic: int
    frequency_hz: float
    mode: int


class SweepResult(TypedDict):
    """One solver's sweep curve: per point QoI statistics, the nominal gear's frequencies, its resonances."""

    parameter: str
    values: List[float]
    diverged: List[bool]
    quantities: Dict[str, SweepQuantity]
    mesh_frequency_hz: List[float]
    natural_frequencies_hz: List[List[float]]
    resonances: List[Resonance]


class _SolverResultRequired(TypedDict):
    label: str
    method: str
    elapsed_s: float
    runs: int
    system_size: int


class SolverResult(_SolverResultRequired, total=False):
    """One solver's output: its series per coordinate and what it reports about itself."""

    samples: Optional[int]
    error_estimate: Optional[float]
    warnings: List[str]
    elements: Optional[List[ElementResult]]
    adaptive: Optional[AdaptiveResult]
    stability: Optional[StabilityResult]
    stability_others: Optional[List[StabilityResult]]
    sensitivity: Optional[SensitivityResult]
    quantities: Optional[Dict[str, Any]]
    series: Dict[str, SeriesResult]
    sweep: Optional[SweepResult]


class _JobResultRequired(TypedDict):
    job_id: str
    solvers: List[SolverResult]


class JobResult(_JobResultRequired, total=False):
    """A job's result as JSON: the time grid and each solver's series (a sweep's: no ``t``, and ``sweep``)."""

    t: List[float]


# --- errors and service routes ---------------------------------------------------------------------------


class FieldError(TypedDict):
    """One problem with a request: where (a JSON path such as ``solvers[0].order``) and why."""

    path: str
    message: str


class _ProblemRequired(TypedDict):
    type: str
    title: str
    status: int
    detail: str


class Problem(_ProblemRequired, total=False):
    """An RFC 9457 problem document, as every error answers."""

    errors: List[FieldError]


class Health(TypedDict):
    """What ``/healthz`` answers."""

    status: str


class PresetParameter(TypedDict):
    """One parameter of a preset: API name, value, unit, description."""

    name: str
    value: float
    unit: str
    description: str


class Preset(TypedDict):
    """A preset's full model (the shape of a spec's ``model``) and its default time grid."""

    name: str
    model: Dict[str, float]
    parameters: List[PresetParameter]
    time: TimeSpec
