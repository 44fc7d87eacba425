"""cosim._engine.Plant: the C++ plant equals cosim.plant bit for bit."""

import math
import time

import numpy as np
import pytest

from cosim import _engine, plant
from cosim.plant import PayloadEvent, PlantParams, WheelStall

N_SAMPLES = 2000

# payload events 10 ms apart, one pair at the same instant (a zero-length cut)
_EVENTS = (PayloadEvent(0.010, 41.0), PayloadEvent(0.0125, 30.0, 1.4),
           PayloadEvent(0.0125, 36.0), PayloadEvent(0.020, 35.0, 0.8))

CONFIGS = {
    "tanh": PlantParams(),
    "coulomb": PlantParams(friction_model="coulomb"),
    "slip-tanh": PlantParams(slip=True),
    "slip-coulomb": PlantParams(slip=True, friction_model="coulomb", mu_traction=0.2,
                                max_substep=1e-4),
    "payload": PlantParams(payload=_EVENTS),
    "payload-slip-coulomb": PlantParams(payload=_EVENTS, slip=True, friction_model="coulomb"),
    # Python ints: the Coulomb products 0 * -1 are ints there (+0, never -0)
    "int-params": PlantParams(m=35, J=1, L=1, friction_w=0, friction_t=5, beta=0,
                              friction_model="coulomb", payload=(PayloadEvent(0.01, 40),)),
    "int-params-slip": PlantParams(friction_w=5, friction_t=0, slip=True, wheel_mass=1,
                                   friction_model="coulomb"),
    # a wheel locks (its rim speed jumps to 0 at a cut), one at a payload event's instant
    "stall-slip": PlantParams(slip=True, stall=(WheelStall(0.0125, 1),)),
    "stall-payload-slip": PlantParams(payload=_EVENTS, slip=True, friction_model="coulomb",
                                      stall=(WheelStall(0.0125, 2), WheelStall(0.015, 3))),
}


def bits(a):
    """The float64 bit patterns (tells -0.0 from 0.0, unlike ==)."""
    return np.asarray(a, dtype=np.float64).view(np.uint64)


def _samples(params, seed):
    """(x, u, t, dt) with zero, small and large velocities, exact zeros for the
    Coulomb sign, and steps that contain a breakpoint, start on one or end on one."""
    rng = np.random.default_rng(seed)
    bps = params.breakpoints
    for i in range(N_SAMPLES):
        x = rng.normal(size=plant.N_STATES)
        x[0:3] *= rng.choice([0.0, 1.0, 10.0])
        x[2] *= 10.0
        scale = rng.choice([0.0, 1e-6, 0.01, 1.0, 30.0, 1e3])
        x[3:6] *= scale
        if rng.random() < 0.5:                # no initial slip
            x[9:12] = plant.P_matrix(x[2], params.L) @ x[3:6]
        else:
            x[9:12] *= scale
        if rng.random() < 0.1:
            x[rng.integers(3, 12, 2)] = 0.0
        u = rng.uniform(-240.0, 240.0, 3) * rng.choice([0.0, 0.1, 1.0])
        dt = float(rng.choice([1e-7, 2e-5, 5e-4, 1e-3, 2.3e-3])) * rng.uniform(0.5, 1.0)
        t = float(rng.uniform(0.0, 0.03))
        if bps and i % 4:
            b = bps[int(rng.integers(len(bps)))]
            where = i % 4
            if where == 1:                    # inside the step
                t = b - dt * rng.uniform(0.01, 0.99)
            elif where == 2:                  # starts on the breakpoint
                t = b
            else:                             # ends on it, exactly
                for _ in range(50):
                    t = b - dt
                    if t + dt == b:
                        break
                    dt *= rng.uniform(0.9, 1.0)
        yield x, u, t, dt


@pytest.mark.parametrize("name", sorted(CONFIGS))
def test_native_step_and_f_bit_identical(name):
    params = CONFIGS[name]
    native = _engine.Plant(params)
    n = ends = 0
    for x, u, t, dt in _samples(params, seed=sorted(CONFIGS).index(name)):
        ref = plant.step(x, u, t, dt, params)
        got = native.step(x, u, t, dt)
        assert np.array_equal(bits(got), bits(ref)), (name, x, u, t, dt)
        for tf in (t, t + dt):
            assert np.array_equal(bits(native.f(tf, x, u)), bits(plant.f(tf, x, u, params))), \
                (name, x, u, tf)
        n += 1
        ends += any(t + dt == b for b in params.breakpoints)
    assert n == N_SAMPLES
    if params.payload:
        assert ends > N_SAMPLES // 8


def test_native_step_over_a_trajectory():
    # a closed loop of steps: each state comes from the previous step
    params = CONFIGS["payload-slip-coulomb"]
    native = _engine.Plant(params)
    x = y = plant.initial_state((0.1, 0.2, 0.3), (0.5, -0.2, 1.0), params)
    dt = 25_000 / 50e6
    for j in range(200):
        u = np.array([math.sin(j / 7.0), math.cos(j / 5.0), 0.3]) * 24.0
        x = plant.step(x, u, j * dt, dt, params)
        y = native.step(y, u, j * dt, dt)
        assert np.array_equal(bits(x), bits(y)), j


def test_native_errors():
    native = _engine.Plant(PlantParams())
    x = plant.initial_state()
    with pytest.raises(ValueError, match=r"^step dt 0\.0, expected > 0 s$"):
        native.step(x, np.zeros(3), 0.0, 0.0)
    with pytest.raises(ValueError, match=r"^step dt nan, expected > 0 s$"):
        native.step(x, np.zeros(3), 0.0, math.nan)
    with pytest.raises(ValueError, match=r"^plant state of shape \(11,\), expected \(12,\)$"):
        native.step(x[:11], np.zeros(3), 0.0, 1e-3)
    with pytest.raises(ValueError, match=r"^plant voltages of shape \(2,\), expected \(3,\)$"):
        native.f(0.0, x, np.zeros(2))
    slip = _engine.Plant(PlantParams(slip=True))
    with pytest.raises(OverflowError, match=r"^cannot convert float infinity to integer$"):
        slip.step(x, np.zeros(3), 0.0, math.inf)


def _min_med_max(fn, runs=5):
    # process CPU time: the machine is shared, wall time counts the others' jobs
    out = []
    for _ in range(runs):
        t0 = time.process_time()
        n = fn()
        out.append((time.process_time() - t0) / n * 1e6)
    out.sort()
    return out[0], out[len(out) // 2], out[-1]


@pytest.mark.parametrize("name", ["tanh", "slip-tanh"])
def test_native_step_speed(name, capsys):
    """Not a timing assertion: prints the CPU cost of one engine-sized step
    (25 000 cycles at 50 MHz), native and Python, min/median/max of 5 runs."""
    params = CONFIGS[name]
    native = _engine.Plant(params)
    x = plant.initial_state((0.0, 0.0, 0.1), (0.3, 0.1, 0.5), params)
    u = np.array([12.0, -3.0, 5.0])
    dt = 25_000 / 50e6

    def run_native(n=20_000):
        y = x
        for j in range(n):
            y = native.step(y, u, j * dt, dt)
        return n

    def run_python(n=300):
        y = x
        for j in range(n):
            y = plant.step(y, u, j * dt, dt, params)
        return n

    nat = _min_med_max(run_native)
    py = _min_med_max(run_python)
    with capsys.disabled():
        print(f"\nplant step ({name}, 0.5 ms): native {nat[0]:.2f}/{nat[1]:.2f}/{nat[2]:.2f} us, "
              f"Python {py[0]:.0f}/{py[1]:.0f}/{py[2]:.0f} us (min/median/max of 5), "
              f"x{py[1] / nat[1]:.0f}")
