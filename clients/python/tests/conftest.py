"""Fixtures: the real `gearuq serve` for the whole session, a client of it, and the repository's examples.

The binary is ``GEARUQ_BIN`` (default ``<repo>/target/debug/gearuq``). A missing binary fails the tests
rather than skipping them: they exist to check the client against the real service.
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import time
from pathlib import Path
from typing import Iterator

import pytest
import requests

from gearuq import Client

REPO = Path(__file__).resolve().parents[3]


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="session")
def gearuq_bin() -> Path:
    """The service binary under test."""
    path = Path(os.environ.get("GEARUQ_BIN") or REPO / "target" / "debug" / "gearuq")
    if not path.is_file():
        pytest.fail(f"no gearuq binary at {path}: build it (cargo build) or set GEARUQ_BIN")
    return path


@pytest.fixture(scope="session")
def service(gearuq_bin: Path, tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    """The base URL of a `gearuq serve` on a fresh SQLite database with two workers; stopped at the end."""
    tmp = tmp_path_factory.mktemp("service")
    port = free_port()
    url = f"http://127.0.0.1:{port}"
    log = open(tmp / "server.log", "wb")
    args = [str(gearuq_bin), "serve", "--addr", f"127.0.0.1:{port}",
            "--database-url", f"sqlite://{tmp}/jobs.db", "--workers", "2"]  # fmt: skip
    server = subprocess.Popen(args, stdout=log, stderr=subprocess.STDOUT)

    def log_tail() -> str:
        log.flush()
        return "\n".join((tmp / "server.log").read_text(errors="replace").splitlines()[-40:])

    try:
        deadline = time.monotonic() + 60
        while True:
            if server.poll() is not None:
                pytest.fail(f"gearuq serve exited with {server.returncode} before answering:\n{log_tail()}")
            try:
                if requests.get(f"{url}/healthz", timeout=2).ok:
                    break
            except requests.ConnectionError:
                pass
            if time.monotonic() > deadline:
                pytest.fail(f"no answer from {url}/healthz after 60 s:\n{log_tail()}")
            time.sleep(0.1)
        yield url
    finally:
        server.terminate()
        try:
            server.wait(timeout=20)
        except subprocess.TimeoutExpired:
            server.kill()
            server.wait()
        log.close()


@pytest.fixture
def client(service: str) -> Client:
    """A client of the session's service."""
    return Client(service)


@pytest.fixture(scope="session")
def quick_spec() -> dict:
    """examples/quick.json: three solvers (pc-4, collocation-16, mc-2000) over 20 mesh periods."""
    return json.loads((REPO / "examples" / "quick.json").read_text())


@pytest.fixture(scope="session")
def quick_cli_result(gearuq_bin: Path, tmp_path_factory: pytest.TempPathFactory) -> dict:
    """The result JSON `gearuq run examples/quick.json --out F` writes."""
    out = tmp_path_factory.mktemp("cli") / "quick.json"
    subprocess.run([str(gearuq_bin), "run", str(REPO / "examples" / "quick.json"), "--out", str(out), "--quiet"],
                   check=True, timeout=300)  # fmt: skip
    return json.loads(out.read_text())


@pytest.fixture(scope="session")
def quick_job(service: str, quick_spec: dict):
    """The quick example, submitted once to the service and waited for (shared by the read-only tests)."""
    job = Client(service).submit(quick_spec).wait(progress=False, timeout=300)
    assert job.status == "succeeded", job.error
    return job


def long_spec() -> dict:
    """A job that runs for a minute or more (many Monte Carlo samples over 100 mesh periods): one to cancel."""
    return {
        "name": "long: to be cancelled",
        "time": {"mesh_periods": 100, "steps_per_period": 100},
        "uncertain": [{"parameter": "wheel_radius", "distribution": {"kind": "normal", "mean": 1.0, "std": 0.05}}],
        "solvers": [{"method": "mc", "samples": 500000, "seed": 1}],
        "outputs": ["x1"],
    }
