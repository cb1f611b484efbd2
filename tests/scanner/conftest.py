"""Shared simulator set-up: one calibration from rendered chessboards per test session
(the scanner session's cache, which `lastwb calibrate --simulate` shares in-process)."""
import os

import pytest

from LastWorkbench.core.scanning.config import load_config

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
FOOT = os.path.join(ROOT, "resources", "samples", "foot_right.stl")


@pytest.fixture(scope="session")
def cfg():
    return load_config()


@pytest.fixture(scope="session")
def sim_calibration(cfg):
    from LastWorkbench.scanner.session import simulated_calibration
    return simulated_calibration(cfg)


@pytest.fixture(scope="session")
def foot_mesh():
    from LastWorkbench.core.scanio import read_scan
    return read_scan(FOOT)
