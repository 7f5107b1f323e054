"""The service's UM-Bridge server, driven by the ``umbridge`` package from PyPI as any UM-Bridge client would.

An evaluation must equal ``gearuq run`` of the same deterministic case (each parameter normal about its
value, one collocation node: the mean is that one run) bit for bit, and bad input must raise, with
UM-Bridge's error type and the field in the message. The README's UM-Bridge example runs as written.
"""

from __future__ import annotations

import json
import re
import subprocess
from pathlib import Path

import pytest
import umbridge
from conftest import REPO

TIME = {"mesh_periods": 5, "steps_per_period": 12}


@pytest.fixture
def model(service: str) -> umbridge.HTTPModel:
    return umbridge.HTTPModel(service + "/umbridge", "gear")


def gearuq_run(gearuq_bin: Path, spec: dict, tmp_path: Path) -> dict:
    """The result JSON of `gearuq run SPEC`."""
    (tmp_path / "spec.json").write_text(json.dumps(spec))
    out = tmp_path / "result.json"
    subprocess.run([str(gearuq_bin), "run", str(tmp_path / "spec.json"), "--out", str(out), "--quiet"],
                   check=True, timeout=120)  # fmt: skip
    return json.loads(out.read_text())


def test_the_model_says_what_it_supports(model: umbridge.HTTPModel) -> None:
    assert model.supports_evaluate()
    assert not (model.supports_gradient() or model.supports_apply_jacobian() or model.supports_apply_hessian())
    config = {"parameters": ["wheel_radius", "motor_torque"], "outputs": ["x1", "rms(dte)"], "time": TIME}
    assert model.get_input_sizes(config) == [2]
    assert model.get_output_sizes(config) == [5 * 12 + 1, 1]
    assert model.get_input_sizes() == [1] and model.get_output_sizes() == [1]  # wheel_radius -> rms(dte)


def test_an_evaluation_equals_gearuq_run_of_the_same_case(
    model: umbridge.HTTPModel, gearuq_bin: Path, tmp_path: Path
) -> None:
    radius, torque = 1.12, 150.0
    config = {"parameters": ["wheel_radius", "motor_torque"], "outputs": ["theta22", "x1"], "time": TIME}
    output = model([[radius, torque]], config)
    spec = {
        "time": TIME,
        "uncertain": [
            {"parameter": "wheel_radius", "distribution": {"kind": "normal", "mean": radius, "std": 0.02}},
            {"parameter": "motor_torque", "distribution": {"kind": "normal", "mean": torque, "std": 5.0}},
        ],
        "solvers": [{"method": "collocation", "nodes": 1}],
        "outputs": ["x1", "theta22"],
    }
    series = gearuq_run(Path(gearuq_bin), spec, tmp_path)["solvers"][0]["series"]
    # JSON numbers parse to the same doubles only when they are the same doubles: == is bit for bit here.
    assert output[0] == series["theta22"]["mean"]
    assert output[1] == series["x1"]["mean"]
    assert len(output[1]) == 5 * 12 + 1 and any(x != 0.0 for x in output[1])


def test_the_default_output_is_one_positive_rms_of_dte(model: umbridge.HTTPModel) -> None:
    (rms,) = model([[1.0]], {"time": TIME})
    assert len(rms) == 1 and rms[0] > 0.0
    assert model([[1.0]], {"time": TIME}) == [rms]  # deterministic


@pytest.mark.parametrize(
    "parameters, config, error",
    [
        ([[-1.0]], {}, r"InvalidInput: input\[0\]\[0\] \(wheel_radius\)"),
        ([[1.0, 2.0]], {}, r"InvalidInput: input\[0\] has 2 values"),
        ([[1.0]], {"outputs": ["x9"]}, r"InvalidInput: config\.outputs\[0\]: unknown output"),
        ([[1.0]], {"parameters": ["teeth_wheel"]}, r"InvalidInput: config\.parameters\[0\]"),
        ([[1.0]], {"time": {"mesh_periods": 0}}, r"InvalidInput: config\.time\.mesh_periods"),
    ],
)
def test_bad_input_raises_with_the_field(model: umbridge.HTTPModel, parameters: list, config: dict, error: str) -> None:
    with pytest.raises(Exception, match=error):
        model(parameters, config)


def test_an_unknown_model_is_refused(service: str) -> None:
    with pytest.raises(Exception, match="not supported by server"):
        umbridge.HTTPModel(service + "/umbridge", "beam")


def test_the_readme_example_runs(service: str) -> None:
    """The repository README's UM-Bridge example, as written, on the default grid."""
    text = (REPO / "README.md").read_text()
    section = text.split("\n## UM-Bridge\n", 1)[1].split("\n## ", 1)[0]
    match = re.search(r"```python\n(.*?)```", section, re.S)
    assert match, "the UM-Bridge section has no python example"
    code = match.group(1)
    assert '"http://127.0.0.1:8080/umbridge"' in code
    names: dict = {}
    exec(code.replace("http://127.0.0.1:8080", service), names)  # noqa: S102 - the README's own code
    assert len(names["rms_dte"]) == 1 and names["rms_dte"][0] > 0.0
    assert len(names["x1"]) == 100 * 100 + 1
