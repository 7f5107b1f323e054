"""Job.wait's progress bar: tqdm's when installed, the text line otherwise, nothing with progress=False."""

from __future__ import annotations

import pytest

import gearuq.progress
from gearuq import Client


def test_wait_draws_a_tqdm_bar_ending_at_100_percent(client: Client, quick_spec: dict, capsys) -> None:
    pytest.importorskip("tqdm", reason="tqdm is not installed: the tqdm bar is not tested")
    assert gearuq.progress._tqdm is not None
    job = client.submit(quick_spec).wait(progress=True, timeout=300)
    out, err = capsys.readouterr()
    assert job.status == "succeeded"
    assert out == ""
    last = err.replace("\r", "\n").strip().splitlines()[-1]
    assert last.startswith(quick_spec["name"][:40])
    assert "100%" in last and "succeeded" in last


def test_wait_without_tqdm_draws_a_text_bar_on_stderr(
    client: Client, quick_spec: dict, capsys, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(gearuq.progress, "_tqdm", None)
    job = client.submit(quick_spec).wait(progress=True, timeout=300)
    out, err = capsys.readouterr()
    assert job.status == "succeeded"
    assert out == ""
    assert err.startswith("\r") and err.endswith("\n")
    frames = [f.rstrip() for f in err[:-1].split("\r")[1:]]
    assert frames[-1] == f"{quick_spec['name'][:40]} [{'#' * 30}] 100% succeeded"
    assert all("[" in f and "%" in f for f in frames)


def test_wait_with_progress_false_prints_nothing(client: Client, quick_spec: dict, capsys) -> None:
    job = client.submit(quick_spec).wait(progress=False, timeout=300)
    assert job.status == "succeeded"
    assert capsys.readouterr() == ("", "")


def test_text_bar_pads_over_a_longer_line(capsys) -> None:
    bar = gearuq.progress.TextBar("job")
    bar.update(0.5, "running")
    bar.update(0.5, "running")  # unchanged: not drawn again
    bar.update(1.0, "ok")
    bar.close()
    err = capsys.readouterr().err
    running = f"\rjob [{'#' * 15}{'-' * 15}]  50% running"
    done = f"\rjob [{'#' * 30}] 100% ok"
    assert err == running + done + " " * (len(running) - len(done)) + "\n"
