"""Shared fixtures: repository paths and the Rust runners the Python results are compared with."""
import json
import pathlib
import subprocess

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
DATA = ROOT / "data"


def runner(name):
    """The release binary of a benchmarks runner, or skip (run_tests.sh builds them)."""
    path = ROOT / "target" / "release" / name
    if not path.exists():
        pytest.skip(f"{path} not built (cargo build --release -p benchmarks --bin {name})")
    return path


def run_json(args, tmp_path):
    out = tmp_path / "report.json"
    subprocess.run([*map(str, args), "--quiet", "--json", str(out)], check=True,
                   capture_output=True, text=True)
    return json.loads(out.read_text())


@pytest.fixture
def intel():
    return DATA / "g2o" / "intel.g2o"


@pytest.fixture
def dubrovnik():
    return DATA / "bal" / "gtsam-dubrovnik-3-7-pre.txt"
