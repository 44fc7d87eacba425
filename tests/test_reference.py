"""The co-simulation reproduces the stored reference logs bit for bit (tests/reference.py).

Every shipped scenario with every controller, first 2 s on the model
backend: bus transfers, output and IRQ events, DAC latches and every
telemetry array must hash to the recorded values.
"""

import pytest

import reference as R


@pytest.mark.slow
@pytest.mark.parametrize("name", R.cases())
def test_reference(name):
    problems = R.compare(name, R.run_streams(name))
    assert not problems, "\n".join(problems)
