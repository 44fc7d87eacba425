"""The co-simulation reproduces the stored reference logs bit for bit (tests/reference.py).

Every shipped scenario with every controller, first 2 s on the model
backend: bus transfers, output and IRQ events, DAC latches and every
telemetry array must hash to the recorded values, with the firmware run as
the compiled image (firmware/c/image.c) and as the Python App and Kernel.
"""

import pytest

import reference as R


@pytest.mark.slow
@pytest.mark.parametrize("image", [True, False], ids=["image", "python"])
@pytest.mark.parametrize("name", R.cases())
def test_reference(name, image):
    # the firmware run as the compiled image (the default where it can) and
    # as its golden model, the Python App on the Python Kernel
    problems = R.compare(name, R.run_streams(name, image=image))
    assert not problems, "\n".join(problems)
