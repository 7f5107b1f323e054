"""A job's result as numpy arrays, with views as an xarray Dataset or a pandas DataFrame.

The service's result JSON (:class:`gearuq.types.JobResult`) holds the time grid ``t`` and, per solver, the
mean and standard deviation of each output coordinate at every t. :class:`Result` keeps the same content
with every series as a float64 array and the solvers keyed by label::

    res.t                          # shape (n,)
    res["pc-4"]["x1"].mean         # shape (n,), the same points as t
    res["mc-2000"]["x1"].mean_stderr

A sweep's result has no ``t`` (each point has its own grid) and no series; each solver's ``sweep`` is a
:class:`Sweep` of arrays over the swept values, NaN where the point diverged::

    sw = res["collocation-16"].sweep
    sw.values                      # shape (points,), e.g. motor_speed_rpm
    sw["rms(dte)"].mean            # shape (points,); sw["rms(dte)"].quantiles["0.95"] likewise
    sw.diverged                    # bool array
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass, field, fields
from typing import Any, Dict, List, Optional

import numpy as np

from .types import (
    AdaptiveResult,
    ElementResult,
    JobResult,
    SensitivityResult,
    SeriesResult,
    SolverResult,
    StabilityResult,
    SweepResult,
)

# The statistics a series may hold, in the order of the service's CSV columns.
_STATS = ("mean", "std", "mean_stderr", "std_stderr")


def _array(values: List[float]) -> np.ndarray:
    return np.asarray(values, dtype=np.float64)


def _maybe_array(values: Optional[List[float]]) -> Optional[np.ndarray]:
    return None if values is None else _array(values)


def _known(cls: type, data: Dict[str, Any]) -> Dict[str, Any]:
    """The entries of ``data`` that ``cls`` has fields for (a newer service may send more)."""
    names = {f.name for f in fields(cls)}
    return {k: v for k, v in data.items() if k in names}


@dataclass
class Series:
    """One coordinate's statistics at every t (the JSON ``SeriesResult``)."""

    mean: np.ndarray
    std: np.ndarray
    mean_stderr: Optional[np.ndarray] = None
    """Standard error of the mean (Monte Carlo only)."""
    std_stderr: Optional[np.ndarray] = None
    """Standard error of the std (Monte Carlo only)."""

    @classmethod
    def from_json(cls, data: SeriesResult) -> "Series":
        """The series of a JSON ``SeriesResult``."""
        return cls(
            mean=_array(data["mean"]),
            std=_array(data["std"]),
            mean_stderr=_maybe_array(data.get("mean_stderr")),
            std_stderr=_maybe_array(data.get("std_stderr")),
        )


def _nan_array(values: List[Optional[float]]) -> np.ndarray:
    """A float64 array with NaN where the JSON has null (a diverged sweep point)."""
    return np.array([np.nan if v is None else v for v in values], dtype=np.float64)


@dataclass
class SweepStatistics:
    """One quantity along a sweep: ``mean``, ``std`` and each quantile, arrays over the points (NaN: diverged)."""

    mean: np.ndarray
    std: np.ndarray
    quantiles: Dict[str, np.ndarray]


@dataclass
class Sweep:
    """A solver's sweep curve (the JSON ``SweepResult``): ``sweep["rms(dte)"]`` is a :class:`SweepStatistics`."""

    parameter: str
    values: np.ndarray
    diverged: np.ndarray
    quantities: Dict[str, SweepStatistics]
    mesh_frequency_hz: np.ndarray
    natural_frequencies_hz: np.ndarray
    """Shape (points, modes): the nominal gear's natural frequencies at each point, Hz."""
    resonances: List[Dict[str, Any]]
    """Where a mesh harmonic meets a natural frequency: ``value``, ``harmonic``, ``frequency_hz``, ``mode``."""

    @classmethod
    def from_json(cls, data: SweepResult) -> "Sweep":
        """The sweep of a JSON ``SweepResult``, its lists as arrays."""
        quantities = {
            name: SweepStatistics(
                mean=_nan_array(q["mean"]),
                std=_nan_array(q["std"]),
                quantiles={p: _nan_array(v) for p, v in q["quantiles"].items()},
            )
            for name, q in data["quantities"].items()
        }
        return cls(
            parameter=data["parameter"],
            values=_array(data["values"]),
            diverged=np.asarray(data["diverged"], dtype=bool),
            quantities=quantities,
            mesh_frequency_hz=_array(data["mesh_frequency_hz"]),
            natural_frequencies_hz=np.asarray(data["natural_frequencies_hz"], dtype=np.float64),
            resonances=[dict(r) for r in data["resonances"]],
        )

    def __getitem__(self, quantity: str) -> SweepStatistics:
        try:
            return self.quantities[quantity]
        except KeyError:
            raise KeyError(f"the sweep has no quantity {quantity!r}; it has {', '.join(self.quantities)}") from None


@dataclass
class SolverOutput:
    """One solver's output (the JSON ``SolverResult``); ``out["x1"]`` is the :class:`Series` of x1."""

    label: str
    method: str
    elapsed_s: float
    series: Dict[str, Series]
    runs: int
    system_size: int
    samples: Optional[int] = None
    error_estimate: Optional[float] = None
    warnings: List[str] = field(default_factory=list)
    elements: Optional[List[ElementResult]] = None
    adaptive: Optional[AdaptiveResult] = None
    stability: Optional[StabilityResult] = None
    stability_others: Optional[List[StabilityResult]] = None
    sensitivity: Optional[SensitivityResult] = None
    quantities: Optional[Dict[str, Any]] = None
    sweep: Optional[Sweep] = None
    """A sweep job's curve (its series are then empty)."""

    @classmethod
    def from_json(cls, data: SolverResult) -> "SolverOutput":
        """The output of a JSON ``SolverResult``, its series (or sweep) as arrays."""
        values = _known(cls, dict(data))
        values["series"] = {name: Series.from_json(s) for name, s in data.get("series", {}).items()}
        sweep = data.get("sweep")
        values["sweep"] = None if sweep is None else Sweep.from_json(sweep)
        return cls(**values)

    def __getitem__(self, output: str) -> Series:
        try:
            return self.series[output]
        except KeyError:
            raise KeyError(f"{self.label} has no series {output!r}; it has {', '.join(self.series)}") from None


def _optional_module(name: str, method: str) -> Any:
    try:
        return importlib.import_module(name)
    except ImportError as e:
        raise ImportError(
            f"Result.{method}() needs {name}: pip install 'gearuq[{name}]' (or pip install {name})"
        ) from e


@dataclass
class Result:
    """A job's result (the JSON ``JobResult``): ``t`` and each solver's output, keyed by label in spec order.

    ``result["pc-4"]`` is a :class:`SolverOutput`; ``result["pc-4"]["x1"].mean`` an array like ``t``.
    """

    job_id: str
    t: np.ndarray
    solvers: Dict[str, SolverOutput]

    @classmethod
    def from_json(cls, data: JobResult) -> "Result":
        """The result of a JSON ``JobResult`` document."""
        solvers = [SolverOutput.from_json(s) for s in data["solvers"]]
        return cls(job_id=data["job_id"], t=_array(data.get("t", [])), solvers={s.label: s for s in solvers})

    def __getitem__(self, label: str) -> SolverOutput:
        try:
            return self.solvers[label]
        except KeyError:
            raise KeyError(f"no solver is labelled {label!r}; the labels are {', '.join(self.solvers)}") from None

    @property
    def labels(self) -> List[str]:
        """The solvers' labels, in the spec's order."""
        return list(self.solvers)

    @property
    def outputs(self) -> List[str]:
        """The coordinates the series cover (none for a stability-only job)."""
        for s in self.solvers.values():
            if s.series:
                return list(s.series)
        return []

    def _with_series(self) -> List[SolverOutput]:
        return [s for s in self.solvers.values() if s.series]

    def to_pandas(self) -> Any:
        """A ``pandas.DataFrame`` indexed by ``t``, with the columns of ``GET /v1/jobs/{id}/result.csv``.

        The columns are ``<label>.<coord>.mean``, ``.std`` (and ``.mean_stderr``, ``.std_stderr`` for Monte
        Carlo), per solver and coordinate. Needs pandas (``pip install 'gearuq[pandas]'``).
        """
        pd = _optional_module("pandas", "to_pandas")
        columns: Dict[str, np.ndarray] = {}
        for s in self._with_series():
            for name, series in s.series.items():
                for stat in _STATS:
                    values = getattr(series, stat)
                    if values is not None:
                        columns[f"{s.label}.{name}.{stat}"] = values
        return pd.DataFrame(columns, index=pd.Index(self.t, name="t"))

    def to_xarray(self) -> Any:
        """An ``xarray.Dataset`` with variables ``mean`` and ``std`` over (``solver``, ``output``, ``t``).

        ``mean_stderr`` and ``std_stderr`` are there too when a solver has them (NaN for the solvers that do
        not). The ``solver`` coordinate holds the labels, with each solver's ``method`` beside it; solvers
        without series (stability scans) are left out. Needs xarray (``pip install 'gearuq[xarray]'``).
        """
        xr = _optional_module("xarray", "to_xarray")
        solvers, outputs = self._with_series(), self.outputs
        coords: Dict[str, Any] = {
            "t": ("t", self.t, {"units": "s"}),
            "solver": [s.label for s in solvers],
            "output": outputs,
            "method": ("solver", [s.method for s in solvers]),
        }
        nan = np.full(self.t.shape, np.nan)
        data_vars = {}
        for stat in _STATS:
            if not any(getattr(s[o], stat) is not None for s in solvers for o in outputs):
                continue
            grid = [[getattr(s[o], stat) if getattr(s[o], stat) is not None else nan for o in outputs] for s in solvers]
            shape = (len(solvers), len(outputs), len(self.t))
            data_vars[stat] = (("solver", "output", "t"), np.array(grid, dtype=np.float64).reshape(shape))
        return xr.Dataset(data_vars, coords=coords, attrs={"job_id": self.job_id})
