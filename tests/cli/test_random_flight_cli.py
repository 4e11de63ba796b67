"""`fpi-cl random-flight`: the study runs as a subcommand and its worst case stays within
4 standard errors of the exact random-flight normaliser; bad input is one line, exit 2."""
from __future__ import annotations

import re

import pytest

from tests.helpers import invoke

pytestmark = pytest.mark.opencl


@pytest.mark.study      # the identity itself: tests/solvers/test_random_flight.py, on the same cases
def test_random_flight_study_agrees_with_the_exact_normaliser():
    result = invoke("random-flight")
    assert result.exit_code == 0, result.output
    rows = [ln for ln in result.stdout.splitlines() if re.match(r"\s*\d+\s", ln)]
    assert len(rows) >= 6
    worst = re.search(r"worst: z = ([+-][0-9.]+)", result.stdout)
    assert worst and abs(float(worst.group(1))) < 4.0


def test_random_flight_bad_device_is_one_line():
    result = invoke("random-flight", "--device", "no-such-device-anywhere")
    assert result.exit_code == 2
    assert result.stderr.count("\n") == 1 and "--device" in result.stderr
