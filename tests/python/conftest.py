"""Shared fixtures: the real 3DMatch pair and the built `d3former` binary to compare with."""

import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
PAIR = ROOT.parent / "shared" / "data" / "real" / "3dmatch-redkitchen-0-6"


@pytest.fixture(scope="session")
def cli():
    """Runs `d3former ARGS...` (the binary `cargo build --release` made, or $D3FORMER_BIN)."""
    binary = Path(os.environ.get("D3FORMER_BIN", ROOT / "target" / "release" / "d3former"))
    assert binary.is_file(), f"{binary} is missing: run `cargo build --release -p d3former` first"

    def run(*args):
        return subprocess.run([str(binary), *map(str, args)], capture_output=True, text=True)

    return run


@pytest.fixture(scope="session")
def pair_paths():
    source, target = PAIR / "source_cloud_bin_6.npy", PAIR / "target_cloud_bin_0.npy"
    assert source.is_file() and target.is_file(), f"{PAIR} is missing: the tests read the real scans"
    return source, target


@pytest.fixture(scope="session")
def pair(pair_paths):
    return tuple(np.load(p) for p in pair_paths)


def cli_json(cli, *args):
    out = cli("register", *args, "--json")
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)
