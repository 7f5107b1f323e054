"""Result.to_pandas and Result.to_xarray (each skipped, with its reason, when its package is missing)."""

from __future__ import annotations

import csv
import io
import sys

import numpy as np
import pytest

from gearuq import Client, Job


def test_to_pandas_has_the_columns_and_values_of_result_csv(client: Client, quick_job: Job) -> None:
    pytest.importorskip("pandas", reason="pandas is not installed: Result.to_pandas is not tested")
    res = quick_job.result()
    df = res.to_pandas()
    # The service's CSV, read with Python's float() (exact, whatever pandas' own parser does).
    header, *rows = csv.reader(io.StringIO(client._request("GET", f"/v1/jobs/{quick_job.id}/result.csv").text))
    expected = np.array([[float(x) for x in row] for row in rows])
    assert header[0] == "t" and list(df.columns) == header[1:]
    assert df.columns[:3].tolist() == ["pc-4.x1.mean", "pc-4.x1.std", "pc-4.y1.mean"]
    assert "mc-2000.x1.mean_stderr" in df.columns and "pc-4.x1.mean_stderr" not in df.columns
    assert df.index.name == "t" and np.array_equal(df.index.to_numpy(), res.t)
    assert np.array_equal(df.index.to_numpy(), expected[:, 0])
    assert np.array_equal(df.to_numpy(), expected[:, 1:])
    assert np.array_equal(df["collocation-16.y1.std"].to_numpy(), res["collocation-16"]["y1"].std)


def test_to_xarray_lays_solver_output_and_time_out_as_dimensions(quick_job: Job) -> None:
    pytest.importorskip("xarray", reason="xarray is not installed: Result.to_xarray is not tested")
    res = quick_job.result()
    ds = res.to_xarray()
    assert dict(ds.sizes) == {"solver": 3, "output": 2, "t": 2001}
    assert ds["solver"].values.tolist() == ["pc-4", "collocation-16", "mc-2000"]
    assert ds["method"].values.tolist() == ["pc", "collocation", "mc"]
    assert ds["output"].values.tolist() == ["x1", "y1"]
    assert ds["t"].attrs["units"] == "s" and np.array_equal(ds["t"].values, res.t)
    assert ds.attrs["job_id"] == quick_job.id
    assert set(ds.data_vars) == {"mean", "std", "mean_stderr", "std_stderr"}
    for label in res.labels:
        for output in res.outputs:
            cell = ds.sel(solver=label, output=output)
            assert np.array_equal(cell["mean"].values, res[label][output].mean)
            assert np.array_equal(cell["std"].values, res[label][output].std)
    assert np.array_equal(ds["mean_stderr"].sel(solver="mc-2000", output="y1").values, res["mc-2000"]["y1"].mean_stderr)
    assert np.isnan(ds["std_stderr"].sel(solver="pc-4").values).all()


def test_views_without_their_package_raise_a_clear_import_error(quick_job: Job, monkeypatch) -> None:
    res = quick_job.result(max_points=10)
    for module, method in (("pandas", res.to_pandas), ("xarray", res.to_xarray)):
        monkeypatch.setitem(sys.modules, module, None)  # makes `import module` fail
        with pytest.raises(ImportError, match=rf"needs {module}: pip install 'gearuq\[{module}\]'"):
            method()
