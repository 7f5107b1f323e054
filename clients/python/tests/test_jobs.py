"""The client against the real service: submit, follow, cancel, list, and results equal to the CLI's."""

from __future__ import annotations

import time
import uuid

import numpy as np
import pytest
from conftest import long_spec

import gearuq
from gearuq import Client, Job, Result


def stride_indices(n: int, m: int) -> list:
    """The service's stride downsampling (src/api/results.rs): m indices over 0..n, first and last kept."""
    if m >= n or n < 2:
        return list(range(n))
    return [(i * (n - 1) * 2 + (m - 1)) // (2 * (m - 1)) for i in range(m)]


def assert_bitwise_equal(actual: np.ndarray, expected: list, what: str) -> None:
    expected_array = np.asarray(expected, dtype=np.float64)
    assert actual.dtype == np.float64, what
    assert actual.shape == expected_array.shape, what
    assert actual.tobytes() == expected_array.tobytes(), f"{what} differs from the CLI's"


def test_submit_returns_a_queued_job_with_the_normalised_spec(client: Client, quick_spec: dict) -> None:
    job = client.submit(quick_spec)
    assert isinstance(job, Job)
    uuid.UUID(job.id)
    assert job.status in ("queued", "running", "succeeded")
    assert job.name == quick_spec["name"]
    assert job.created_at.tzinfo is not None
    assert job.spec["preset"] == "guerine2015"
    assert [s["label"] for s in job.spec["solvers"]] == ["pc-4", "collocation-16", "mc-2000"]
    assert job.wait(progress=False, timeout=300) is job
    assert job.status == "succeeded" and job.progress == 1.0 and job.done
    assert job.finished_at is not None and job.finished_at >= job.created_at


def test_result_equals_the_cli_output_bit_for_bit(quick_job: Job, quick_cli_result: dict) -> None:
    res = quick_job.result()
    assert isinstance(res, Result)
    assert res.job_id == quick_job.id
    assert_bitwise_equal(res.t, quick_cli_result["t"], "t")
    assert res.labels == [s["label"] for s in quick_cli_result["solvers"]] == ["pc-4", "collocation-16", "mc-2000"]
    assert res.outputs == ["x1", "y1"]
    for expected in quick_cli_result["solvers"]:
        out = res[expected["label"]]
        for key in ("method", "runs", "system_size", "samples", "error_estimate"):
            assert getattr(out, key) == expected.get(key), f"{out.label}.{key}"
        assert list(out.series) == list(expected["series"])
        for name, series in expected["series"].items():
            for stat in ("mean", "std", "mean_stderr", "std_stderr"):
                if stat in series:
                    assert_bitwise_equal(getattr(out[name], stat), series[stat], f"{out.label}.{name}.{stat}")
                else:
                    assert getattr(out[name], stat) is None
    # Monte Carlo carries standard errors; the deterministic methods do not.
    assert res["mc-2000"]["x1"].mean_stderr is not None and res["pc-4"]["x1"].mean_stderr is None


def test_time_grid_has_every_step_from_zero_to_the_last_period(quick_job: Job, quick_spec: dict) -> None:
    t = quick_job.result().t
    time_spec = quick_spec["time"]
    assert len(t) == time_spec["mesh_periods"] * time_spec["steps_per_period"] + 1 == 2001
    assert t[0] == 0.0
    assert t[-1] == 0.02  # 20 mesh periods of 1 ms
    assert np.all(np.diff(t) > 0)


def test_result_view_keeps_some_outputs_and_downsamples(quick_job: Job) -> None:
    full = quick_job.result()
    view = quick_job.result(outputs=["x1"], max_points=101)
    idx = stride_indices(len(full.t), 101)
    assert len(view.t) == 101 and view.t[0] == 0.0 and view.t[-1] == full.t[-1]
    assert np.array_equal(view.t, full.t[idx])
    for label in full.labels:
        assert list(view[label].series) == ["x1"]
        assert np.array_equal(view[label]["x1"].mean, full[label]["x1"].mean[idx])
        assert np.array_equal(view[label]["x1"].std, full[label]["x1"].std[idx])
    assert quick_job.result(outputs="y1").outputs == ["y1"]
    with pytest.raises(KeyError, match="x1"):
        view["pc-4"]["y1"]
    with pytest.raises(KeyError, match="pc-4"):
        view["nope"]


def test_job_reads_the_same_job_back(client: Client, quick_job: Job) -> None:
    again = client.job(quick_job.id)
    assert again.id == quick_job.id and again.status == "succeeded"
    assert again.spec == quick_job.spec
    assert again.finished_at == quick_job.finished_at
    assert again.refresh() is again


def test_cancel_of_a_running_job_ends_cancelled(client: Client) -> None:
    job = client.submit(long_spec())
    for _ in job.events(timeout=120):
        if job.status == "running" and job.progress > 0:
            break
    assert job.status == "running", f"the long job never started running: {job}"
    started = time.monotonic()
    assert job.cancel() is job
    assert job.cancel_requested or job.status == "cancelled"
    job.wait(progress=False, timeout=120)
    assert job.status == "cancelled"
    assert job.progress < 1.0
    assert time.monotonic() - started < 60, "the cancel took as long as the job"
    with pytest.raises(gearuq.ResultNotReady) as caught:
        job.result()
    assert caught.value.status == 409 and caught.value.type == "urn:gearuq:problem:result-not-ready"


def test_delete_removes_a_job_and_later_requests_are_not_found(client: Client) -> None:
    job = client.submit(long_spec())
    assert job.delete() is None
    with pytest.raises(gearuq.NotFound):
        job.refresh()
    with pytest.raises(gearuq.NotFound):
        job.delete()


def test_idempotency_key_returns_the_same_job(client: Client, quick_spec: dict) -> None:
    key = f"python-client-{uuid.uuid4()}"
    first = client.submit(quick_spec, idempotency_key=key)
    again = client.submit(quick_spec, idempotency_key=key)
    assert again.id == first.id
    other = dict(quick_spec, name="another body")
    with pytest.raises(gearuq.IdempotencyKeyReused) as caught:
        client.submit(other, idempotency_key=key)
    assert caught.value.status == 422
    assert caught.value.errors == [{"path": "Idempotency-Key", "message": "was already used with a different body"}]
    first.wait(progress=False, timeout=300)


def test_list_follows_the_cursor_across_pages(client: Client, quick_spec: dict) -> None:
    submitted = [client.submit(dict(quick_spec, name=f"list {i}")) for i in range(5)]
    newest_first = [j.id for j in reversed(submitted)]
    # Pages of two: the five newest jobs span three pages, and come back newest first without repeats.
    listed = [j.id for j in client.list(limit=5, page_size=2)]
    assert listed == newest_first
    assert [j.id for j in client.list(limit=3, page_size=500)] == newest_first[:3]
    assert list(client.list(limit=0)) == []
    everything = [j.id for j in client.list(page_size=3)]
    assert len(everything) == len(set(everything)) and everything[:5] == newest_first
    assert all(isinstance(j, Job) and j.name for j in client.list(limit=5, page_size=2))
    for job in submitted:
        job.wait(progress=False, timeout=300)
    succeeded = list(client.list(status="succeeded", page_size=4))
    assert set(newest_first) <= {j.id for j in succeeded}
    assert all(j.status == "succeeded" for j in succeeded)


def test_preset_and_health(client: Client) -> None:
    assert client.health() == {"status": "ok"}
    preset = client.preset()
    assert preset["name"] == "guerine2015"
    assert preset["model"] == {p["name"]: p["value"] for p in preset["parameters"]}
    assert "wheel_radius" in preset["model"]
    assert preset["time"]["mesh_periods"] > 0 and preset["time"]["steps_per_period"] > 0
    with pytest.raises(gearuq.NotFound):
        client.preset("no-such-preset")
