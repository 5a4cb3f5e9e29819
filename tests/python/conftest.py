"""Shared fixtures of the masbatch tests. ctest runs them with PYTHONPATH at the build
tree's python/ folder, MAS_ENV_TRACE at the env_trace tool and MAS_THREADS at 2."""

import os
import pathlib

import pytest

import masbatch

SOURCE_DIR = pathlib.Path(os.environ.get("MAS_SOURCE_DIR", pathlib.Path(__file__).resolve().parents[2]))

# Small, fast settings of every environment, whose episodes end within a few steps.
SMALL_CONFIG = {
    "toyhop": {"episode_steps": 4},
    "halfcheetah": {"episode_steps": 5},
    "reach": {"episode_steps": 6},
    "car": {"rays": 4, "max_deviation": 0.3},
}


def pytest_configure(config):
    masbatch.set_num_threads(int(os.environ.get("MAS_THREADS", "0")))


@pytest.fixture(params=sorted(SMALL_CONFIG))
def env_name(request):
    return request.param


@pytest.fixture
def env_trace():
    path = os.environ.get("MAS_ENV_TRACE")
    if not path:
        pytest.fail("MAS_ENV_TRACE is not set: run these tests through ctest, or point it at <build>/tests/env_trace")
    return path

