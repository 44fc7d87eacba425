"""Closed-loop co-simulation: ``omnisopc run SCENARIO``.

plant → encoder pins → QEP IP → bus → firmware (RTOS, drivers, controller)
→ DAC IP → DAC board → plant, all on one clock of FPGA cycles
(:mod:`cosim.engine`).

``omnisopc run SCENARIO [--controller NAME] [--backend model|pysim|verilator]
[--firmware python|c] [--clock-hz HZ] [--control-hz HZ] [--duration S] [--seed N]
[--out DIR] [--waves T0:T1] [--no-ideal] [--quiet]
[--listen HOST:PORT [--token T] [--realtime] [--wait-client S]]``,
``omnisopc run --replay RUN_DIR``

``--listen`` serves the firmware's PC link as a TCP endpoint (loopback only
unless ``--token``; the frames delivered are recorded with their cycles in
``link.jsonl``) and ``--replay`` reproduces such a run bit for bit with no
client (:mod:`cosim.pc_link`, ``docs/pc_link.md``).

``--firmware c`` (the default) runs the controller (:class:`firmware.c.CController`),
its reference trajectory and the odometry compiled from ``firmware/c/``, in
single precision, in the co-simulated firmware: the code one would flash,
whose compiled control job the cost model's calibration measured.
``--firmware python`` runs the Python model of the same code in double
precision (the readable one; it is charged the same cycles, so it is a
what-if of precision, not of timing). A ``--firmware python`` run folder
defaults to ``runs/<scenario>-<controller>-<backend>-python/``.

The run folder (default ``runs/<scenario>-<controller>-<backend>/``,
:class:`cosim.runner.RunFolder`) holds: ``scenario.toml`` (copy),
``metrics.json`` (the ideal runner's metrics plus CPU load, deadline misses,
control latency, QEP error counts, backend speed, and ``provenance``;
``"complete": false`` until the run ends, so an interrupted or failed run
says so), ``telemetry.npz`` (true pose, odometry pose, reference, errors, DAC
codes, voltages, estimates per control period, with their units in
``signals``), PNG plots (:mod:`cosim.plots`) that overlay the ideal-mode
result (computed in a forked worker while the co-simulation runs), and with
``--waves`` a VCD of that window (:mod:`cosim.waves`: the SoPC's pins, IRQ,
bus transfers, motor voltages).

The model backend needs no Amaranth: nothing on its path imports it (the
pysim backend loads it when it is built).

The seed draws the encoders' initial phase (where each wheel sits between
two counts); the same scenario and seed give bit-identical results.
"""

from __future__ import annotations

import argparse
import cProfile
import random
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from firmware.app import AppConfig, build_app
from firmware.control import make_controller
from firmware.hal import HAL
from firmware.rtos import Kernel
from hdl.spec.dac import BITS as DAC_BITS
from hdl.spec.qep import block_name
from hdl.spec.soc import SoPCConfig, memory_map, system

from . import plant as pl
from .analog import AnalogParams
from .backend import make_backend, BACKENDS
from .encoder import EncoderParams
from .engine import fill_waves, hardware_side
from .metrics import run_metrics
from .args import UserError, check_seconds, check_window, nonneg_int, out_folder, positive_int, \
    seconds, window
from .runner import Progress, RunFolder, describe_error, gc_paused, profiled, write_profile
from .scenario import CONTROLLER_NAMES, QEP_BLOCKS, Scenario, ScenarioError, load_scenario, \
    with_rates

__all__ = ["run_cosim", "run_case_cosim", "add_parser", "CoSimResult", "FIRMWARES",
           "DEFAULT_FIRMWARE", "resolve_firmware", "case_config",
           "firmware_controller"]

#: what computes the control law in the co-simulated firmware (``--firmware``)
FIRMWARES = ("python", "c")
#: the firmware a co-simulation runs unless told (``firmware=None``): the C
#: build, single precision, the code the cost model's calibration measured, for
#: a law the C has (:func:`resolve_firmware`; ``--firmware python`` runs the
#: readable double-precision model of it, charged the same cycles)
DEFAULT_FIRMWARE = "c"


@dataclass
class CoSimResult:
    out_dir: Path | None
    metrics: dict
    telemetry: list = field(default_factory=list)
    #: ``--profile``'s summary (:func:`cosim.runner.write_profile`), else None
    profile: str | None = None


def _check_dac(hw):
    if hw.dac_bits != DAC_BITS:
        raise ScenarioError(f"hardware.dac.bits = {hw.dac_bits!r}: the co-simulated SoPC drives "
                            f"the AD7541, a {DAC_BITS}-bit DAC (other resolutions: the ideal "
                            f"and sampled modes only)")
    return hw


def _check_firmware(firmware, *, load=False):
    """``firmware`` if it is one of :data:`FIRMWARES`; with ``load``, the C
    library loaded (built if need be) for ``"c"``; else :class:`UserError`."""
    if firmware not in FIRMWARES:
        raise UserError(f"firmware: expected one of {list(FIRMWARES)}, got {firmware!r}")
    if load and firmware == "c":
        from firmware.c import CBuildError, library
        try:
            library()
        except CBuildError as e:
            raise UserError(f"firmware: {e}") from None
    return firmware


def _c_laws() -> list:
    """The controllers the C firmware (``firmware/c``) has a build of; none
    where the C library cannot be built."""
    from firmware.c import CBuildError, library
    try:
        return library().omnifw_controllers().decode().split(";")
    except CBuildError:
        return []


def resolve_firmware(firmware, controller: str) -> str:
    """The firmware a run of ``controller`` runs: ``firmware`` as asked (one of
    :data:`FIRMWARES`; ``"c"`` for a law the C has no build of is a
    :class:`UserError`), or for ``None`` :data:`DEFAULT_FIRMWARE` where the C has
    the law, else ``"python"`` (a controller added in Python only, or no C
    compiler: a note on standard error says so)."""
    if firmware is not None:
        _check_firmware(firmware, load=True)
    if firmware == "python":
        return firmware
    laws = _c_laws()
    if firmware == "c":
        if controller not in laws:
            raise UserError(f"firmware: the C firmware has no build of controller "
                            f"{controller!r} (firmware/c has {laws}); run it with "
                            f"--firmware python")
        return firmware
    if controller in laws:
        return DEFAULT_FIRMWARE
    print(f"note: controller {controller!r} has no C build (firmware/c) or the C firmware "
          f"cannot be built: the Python firmware runs it", file=sys.stderr)
    return "python"


def case_config(sc: Scenario, case, hw=None, **overrides) -> AppConfig:
    """The firmware's :class:`firmware.app.AppConfig` for a case of a scenario:
    its hardware (``hw``, default the scenario's), the robot's geometry and
    the case's start pose, with ``overrides`` of its fields."""
    return AppConfig.from_hardware(hw or sc.hardware, L=sc.plant.L, R=sc.plant.R,
                                   pose0=tuple(case.pose0), **overrides)


def firmware_controller(firmware: str, name: str, reference, dt: float, u_max: float,
                        params: dict):
    """The controller the firmware runs: the Python law (``"python"``, as
    :func:`firmware.control.make_controller` builds it from ``params``) or its
    C build (``"c"``: :class:`firmware.c.CController` around the same law built
    in single precision, the source of its parameters)."""
    if _check_firmware(firmware, load=True) == "python":
        return make_controller(name, reference, dt, u_max, **params)
    from firmware.c import CController
    return CController(make_controller(name, reference, dt, u_max, **dict(params, float32=True)))


def run_case_cosim(sc: Scenario, case, controller: str, duration: float, *, backend="model",
                   hw=None, seed=0, plant_step=None, progress=None, sink=None,
                   waves=None, trace=False, configure=None, app_config=None,
                   inject=None, firmware=None, link=None,
                   profile=None, image=None) -> tuple[dict, dict]:
    """Co-simulate one case; return ``(telemetry, report)``.

    ``sink`` (a list) receives the telemetry dict as it grows, so that an
    interrupted caller can still save what was done. ``waves`` is a
    :class:`cosim.waves.WaveRecorder` to fill. With ``trace``, the
    report also holds every bus transfer and every output event (the
    backend-equivalence test compares them). ``configure(side)`` is called with
    the native engine before the firmware starts (tests switch on its
    diagnostics there). ``app_config`` (a dict) overrides fields of the
    firmware's :class:`firmware.app.AppConfig`. ``inject`` (the fault campaign,
    :mod:`cosim.faults`): ``inject.arm(side, app, hal)`` before the firmware
    starts, ``inject.period(t)`` after every control period. ``firmware``:
    one of :data:`FIRMWARES` (:func:`firmware_controller`), or None for the
    default (:func:`resolve_firmware`). ``link``: a
    :class:`cosim.pc_link.LinkIO` (the TCP bridge, a replay): the firmware runs
    its PC link (``app_config`` gives its settings) and the loop calls
    ``link.period`` at every control-period boundary. ``profile``: a
    :class:`cProfile.Profile` enabled around the loop. ``image``: run the
    started firmware as the compiled image (:mod:`firmware.c.image`: the
    same cycles, transfers and telemetry, without Python between the periods)
    — None where it can (the C firmware, no fault injection, no link, a
    configuration the image has), True (a :class:`UserError` where it
    cannot), False never; the report's ``engine.firmware_image`` says which
    ran.
    """
    firmware = resolve_firmware(firmware, controller)
    hw = _check_dac(hw or sc.hardware)
    clock, rate = hw.clock_hz, hw.control_hz
    period = clock // rate
    config = hw.sopc()
    # the model backend lives inside the native engine; the others are objects
    if link is not None and backend != "model":
        raise UserError(f"backend {backend!r}: the PC link runs on the model backend only")
    be = None if backend == "model" else make_backend(backend, config)
    img = None
    try:
        rng = random.Random(seed)
        x0 = pl.initial_state(case.pose0, params=sc.plant)
        lines = hw.counts_per_rev // 4
        enc = EncoderParams(lines=lines, gear_ratio=float(hw.gear_ratio))
        # a random encoder phase: the wheel sits somewhere between two counts
        x0[6:9] = [rng.random() * 2 * np.pi / enc.counts_per_wheel_rev for _ in range(3)]
        analog = AnalogParams(vref=hw.dac_vref, bipolar=True, amp_gain=hw.u_max / hw.dac_vref,
                              v_sat=hw.u_max, clock_hz=clock)
        side = hardware_side(backend=be or "model", config=config, plant_params=sc.plant,
                             x0=x0, encoders=[enc] * 3, analog=analog,
                             plant_step=plant_step or period // 2, link=link is not None)
        side.trace = trace
        if waves is not None:
            side.set_waves(waves.c0, waves.c1)
        if configure is not None:
            configure(side)
        kernel = Kernel(side, ticks_per_sec=rate)
        hal = HAL(side, be.memory_map if be is not None else memory_map(config))
        ctrl = firmware_controller(firmware, controller, case.reference, 1.0 / rate, hw.u_max,
                                   sc.controller_params(controller))
        cfg = case_config(sc, case, hw, **dict(app_config or {},
                                                **({"link": True} if link else {})))
        rebuild = None
        if link is not None:
            params = sc.controller_params(controller)

            def rebuild(reference, gains):
                return firmware_controller(firmware, controller, reference, 1.0 / rate,
                                           hw.u_max, dict(params, **gains))
        app = build_app(kernel, hal, controller=ctrl, config=cfg, code=firmware,
                        rebuild=rebuild)
        if inject is not None:
            inject.arm(side, app, hal)
        n = int(round(duration * rate))
        # per control period: t and the reference pose appended (Python floats,
        # turned into arrays by _assemble), the plant state written in place
        truth = {"t": [], "x": np.full((n, pl.N_STATES), np.nan), "ref_pose": [], "n": 0}
        if sink is not None:
            sink += [truth, app]
        # the reference pose as reference.at(t).pose has it, without the arrays
        ref_at = case.reference.at_scalar
        if link is not None:        # the reference the firmware follows now
            def ref_at(t):
                return app.ctrl.reference.at_scalar(t)
            link.attach(side, config)
        wall0 = time.perf_counter()
        with gc_paused(), profiled(profile):
            app.main()
            start = side.now()
            img, why = _image(image, app, side, firmware, inject, link)
            image_note = {"used": img is not None, "why_not": why}
            run_until, now, state_into = kernel.run_until, side.now, side.state_into
            ts, xs, refs = truth["t"], truth["x"], truth["ref_pose"]
            k = 0
            # the compiled firmware, a call per chunk of periods (the progress and
            # an interrupt come between two; each brings the App up to date)
            while img is not None and k < n:
                k1 = min(n, k + img.run_periods)
                for c in img.run(start, period, k, k1, xs):
                    t = c / clock
                    ts.append(t)
                    refs.append(ref_at(t)[3])
                    truth["n"] += 1
                    if progress:
                        progress(t)
                k = k1
            for k in range(k, n):
                run_until(start + (k + 1) * period)
                if link is not None:
                    link.period(now())
                t = now() / clock
                ts.append(t)
                state_into(xs, k)
                refs.append(ref_at(t)[3])
                truth["n"] = k + 1
                if progress:
                    progress(t)
                if inject is not None:
                    inject.period(t)
        wall = time.perf_counter() - wall0
        tel = _assemble(truth, app.telemetry())
        report = app.report()
        cycles = side.now()
        stats = side.encoder_stats()
        report["engine"] = {
            "backend": backend, "cycles": cycles, "wall_s": wall,
            "cycles_per_s": cycles / wall if wall else None,
            "real_time_factor": (cycles / clock) / wall if wall else None,
            "plant_windows": side.windows, "window_cuts": side.cuts,
            "bus_cycles": side.bus_cycles, "bus_transfers": side.bus_transfers,
            "latch_events": len(side.latch_events()),
            # pin events the hardware was given over the whole run (the encoder
            # statistics below start again at every resync, i.e. at every latch)
            "encoder_pin_events": side.pin_events,
            "encoder_events_since_resync": sum(s["events"] for s in stats),
            "encoder_merged_edges_since_resync": sum(s["merged"] for s in stats),
            "encoder_resyncs": side.resyncs,
            "firmware_image": image_note,
        }
        if trace:
            report["trace"] = {"transfers": [(c, k, a, d, r)
                                             for c, _n, k, a, d, r in side.transfers()],
                               "outputs": side.output_log(),
                               "latches": side.latch_events()}
        if waves is not None:
            fill_waves(side, waves)
        if link is not None:
            link.close()
            report["link_io"] = link.report()
        return tel, report
    finally:
        if img is not None:
            img.close()
        if link is not None:
            link.close()
        if be is not None:
            be.close()


#: ``--image``: the ``image`` of :func:`run_case_cosim`
IMAGE_CHOICES = {"auto": None, "on": True, "off": False}


def _image(image, app, side, firmware, inject, link):
    """The :class:`firmware.c.image.FirmwareImage` of ``app`` and why not,
    per ``image`` (:func:`run_case_cosim`): ``(image or None, reason or None)``."""
    if image is False:
        return None, "not asked (image=False)"
    why = _image_refusal(firmware, inject, link)
    if why is None:
        from firmware.c.image import FirmwareImage, why_not
        why = why_not(app, side)
        if why is None:
            return FirmwareImage(app, side), None
    if image:
        raise UserError(f"the firmware image cannot run this case: {why}")
    return None, why


def _image_refusal(firmware, inject, link) -> str | None:
    """Why the firmware image cannot run, known before the App is built (the
    rest: :func:`firmware.c.image.why_not`), or None."""
    return ("the Python firmware was asked" if firmware != "c" else
            "the fault campaign reaches into the Python firmware" if inject is not None else
            "the PC link runs in Python" if link is not None else None)


def _assemble(truth, fw):
    """Per control period: truth (plant) next to what the firmware saw and did."""
    n = truth["n"]
    m = min(n, len(fw.get("t", [])))
    tel = {"t": np.array(truth["t"][:m], dtype=float), "x": truth["x"][:m],
           "ref_pose": np.array(truth["ref_pose"][:m], dtype=float).reshape(m, 3)}
    nan3 = np.full((m, 3), np.nan)
    for key, src in (("U", "U"), ("U_demand", "U_demand"), ("est", "est"),
                     ("odo_pose", "pose"), ("odo_rate", "pose_rate"),
                     ("wheel_speed_est", "wheel_speed"), ("ctrl_ref_pose", "ref_pose"),
                     ("Ze", "Ze")):
        tel[key] = np.asarray(fw[src][:m], dtype=float) if src in fw else nan3
    for key in ("dac_value", "counts"):
        if key in fw:
            tel[key] = np.asarray(fw[key][:m])
    for key in ("release_cycle", "snap_cycle", "dac_cycle"):
        if key in fw:
            tel[key] = np.asarray(fw[key][:m])
    from .metrics import errors
    tel["pos_err"], tel["heading_err"] = errors(tel)       # true pose against the reference
    return tel


def run_cosim(scenario, controller=None, *, backend="model", clock_hz=None, control_hz=None,
              qep=None, duration=None, seed=0, out=None, waves=None, ideal=True, plots=True,
              progress=True, cases=None, firmware=None, link=None,
              token=None, token_sha256=None, profile=False, image=None) -> CoSimResult:
    """Co-simulate a scenario and write its run folder (see the module docs).

    ``link``: a :class:`cosim.pc_link.LinkIO` (:class:`~cosim.pc_link.TcpBridge`,
    :class:`~cosim.pc_link.Replay`) for the firmware's PC link, or None (the
    link runs all the same, with no frames, when the scenario's ``[link]
    enabled``); ``token``: the token a ``hello`` must carry (``token_sha256``:
    its digest, as a replay has it from the recorded options). With the link,
    one case is run (the first, or ``cases[0]``) and the run folder gets
    ``link.jsonl`` (every frame in and out, with its cycle). ``profile``: the
    loops run under cProfile, and the folder gets ``profile.txt`` and
    ``profile.pstats`` (:func:`cosim.runner.write_profile`; the summary is
    ``CoSimResult.profile``). ``image``: as :func:`run_case_cosim`'s.
    """
    if firmware is not None:
        _check_firmware(firmware)
    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    if link is None and sc.link.get("enabled"):
        from .pc_link import LinkIO
        link = LinkIO()
    if token is not None and (not isinstance(token, str) or not token or
                              len(token.encode("utf-8")) > 64):
        raise UserError(f"--token {token!r}: expected 1..64 bytes of text")
    controller = controller or sc.controller
    if controller not in CONTROLLER_NAMES:
        raise ScenarioError(f"controller {controller!r}, expected one of {list(CONTROLLER_NAMES)}")
    if backend not in BACKENDS:
        raise UserError(f"backend {backend!r}, expected one of {sorted(BACKENDS)}")
    firmware = resolve_firmware(firmware, controller)
    if image and _image_refusal(firmware, None, link):     # refused before a file is written
        raise UserError(f"--image on: the firmware image cannot run this case: "
                        f"{_image_refusal(firmware, None, link)}")
    hw = _check_dac(with_rates(sc, clock_hz, control_hz, qep))
    duration = sc.duration if duration is None else check_seconds(duration)
    if waves:
        check_window(waves, duration)
    selected = list(sc.cases) if cases is None else [sc.cases[i] for i in cases]
    link_cfg = None
    if link is not None:
        from firmware.link.comm import token_digest
        selected = selected[:1]
        cases = [0] if cases is None else list(cases)[:1]
        link_cfg = dict(link_timeout_ms=sc.link["timeout_ms"], link_ramp_ms=sc.link["ramp_ms"],
                        link_token_sha256=token_sha256 if token_sha256 is not None
                        else token_digest(token or ""))
    # (a run of the other firmware than the default's in a folder of its own)
    other = firmware != DEFAULT_FIRMWARE
    # (and of the time-multiplexed QEP, as a board's build folder)
    qep_name = block_name(hw.qep_tdm)
    out_dir = Path(out) if out else \
        Path("runs") / (f"{sc.name}-{controller}-{backend}{'-' + firmware if other else ''}"
                        f"{'-tdm' if hw.qep_tdm else ''}")
    labels = [c.label or "main" for c in selected]
    head = {"scenario": sc.name, "controller": controller, "mode": "cosim", "backend": backend,
            "clock_hz": hw.clock_hz, "control_hz": hw.control_hz, "duration": duration,
            "seed": seed, "u_max": hw.u_max, "steady_from": sc.steady_from, "cases": labels,
            "qep": qep_name}
    options = {"mode": "cosim", "controller": controller, "backend": backend,
               "clock_hz": hw.clock_hz, "control_hz": hw.control_hz, "qep": qep_name,
               "duration": duration,
               "seed": seed, "cases": labels,
               "case_indices": None if cases is None else [int(i) for i in cases],
               "waves": list(waves) if waves else None, "ideal_overlay": bool(ideal and plots)}
    if link_cfg is not None:
        options["link"] = dict(link_cfg, kind=type(link).__name__)
    # (a folder without it is a Python run of before the C was the default)
    head["control_code"] = options["control_code"] = firmware
    folder = RunFolder(out_dir, head, sc.raw.get("_text", ""), options)
    # the figure workers start now: the ideal-mode runs of the overlay and
    # matplotlib's import go on beside the co-simulation
    figures = _Figures(sc, selected, controller, duration, ideal) if plots else None
    tels, reports = [], []
    error = None
    prof = cProfile.Profile() if profile else None
    try:
        for i, case in enumerate(selected):
            lab = f"{sc.name}/{controller}/{backend}" + (f"/{firmware}" if other else "") + \
                (f" {case.label}" if case.label else "")
            prog = Progress(lab, duration, enabled=progress)
            sink = []
            rec = None
            if waves and i == 0:
                from .waves import WaveRecorder
                # the board pins and their widths from the SoPC's description
                pins = system(hw.sopc()).pins
                rec = WaveRecorder(int(waves[0] * hw.clock_hz), int(waves[1] * hw.clock_hz),
                                   inputs=pins("in"), outputs=pins("out"),
                                   clock_hz=hw.clock_hz)
            try:
                tel, rep = run_case_cosim(sc, case, controller, duration, backend=backend,
                                          hw=hw, seed=seed + i,
                                          progress=prog if prog.active else None, sink=sink,
                                          waves=rec, firmware=firmware, link=link,
                                          app_config=link_cfg, profile=prof, image=image)
            except BaseException:
                if len(sink) == 2 and sink[0]["n"]:
                    tels.append(_assemble(sink[0], sink[1].telemetry()))
                raise
            finally:
                prog.done()
            tels.append(tel)
            reports.append(rep)
            if rec is not None:
                rec.write(out_dir / "waves.vcd")
    except BaseException as e:
        error = describe_error(e)
        if figures is not None:
            figures.cancel()
        raise
    finally:
        m, done = run_metrics(tels, labels, hw.u_max, sc.steady_from)
        if reports:
            m["firmware"] = reports if len(reports) > 1 else reports[0]
            m["cpu_load_percent"] = [r["rtos"].get("cpu_usage_pct")
                                     for r in reports]
            m["deadline_misses"] = sum(r["rtos"]["deadline_misses"] for r in reports)
            m["overruns"] = sum(r["overruns"] for r in reports)
            m["qep_phase_errors"] = [r["phase_errors"] for r in reports]
            m["real_time_factor"] = [r["engine"]["real_time_factor"] for r in reports]
        if link is not None:
            from .pc_link import RECORD_NAME
            link.write_record(out_dir / RECORD_NAME)
            if reports and "link_io" in reports[0]:
                m["link_io"] = reports[0]["link_io"]
        m = folder.finish(m, tels, labels, error)
    if figures is not None and done:
        figures.draw(done, out_dir,
                     (f"{sc.name} / {controller} / {backend} (co-simulated)",
                      f"{sc.name} / {controller}: co-simulated on {backend} vs ideal mode"),
                     hw.u_max)
    elif figures is not None:
        figures.cancel()
    summary = write_profile(prof, out_dir) if prof is not None else None
    return CoSimResult(out_dir, m, tels, summary)


def _ideal_runs(sc, cases, controller, duration):
    from .ideal import run_case
    return [run_case(sc, c, controller, duration) for c in cases]


def _draw(names, done, ideal_tels, out_dir, titles, u_max) -> list[Path]:
    """The figures ``names`` (:data:`cosim.plots.RUN_FIGURES` and ``"overlay"``)."""
    from .plots import plot_overlay, plot_run
    files = plot_run(done, out_dir, titles[0], u_max,
                     figures=[n for n in names if n != "overlay"])
    if "overlay" in names:
        files.append(plot_overlay(done, ideal_tels, out_dir / "cosim_vs_ideal.png", titles[1]))
    return files


def _figure_child(conn, names, ideal_args, parent_ends=()):
    """A figure worker: the ideal-mode runs (if it has the overlay), matplotlib
    imported and warmed up, then the figures of the job the parent sends.

    ``parent_ends``: the parent's ends of the workers' pipes, which the fork
    copied into this one; closed at once, so that the parent's end is the only
    one left and a parent that dies (killed, say) is an EOF here, not a worker
    blocked for ever."""
    import os
    for c in parent_ends:
        c.close()
    os.nice(5)                             # the co-simulation beside it goes first
    try:
        ideal_tels = _ideal_runs(*ideal_args) if ideal_args else None
        from .plots import warm_up
        warm_up()
        job = conn.recv()
        if job is not None:                # None: cancelled
            conn.send((True, _draw(names, job[0], ideal_tels, *job[1:])))
    except EOFError:
        pass                               # the parent went away
    except BaseException as e:  # noqa: BLE001 - reported to the parent
        conn.send((False, describe_error(e)))
    finally:
        conn.close()


class _Figures:
    """The run's PNGs, drawn by two forked workers started before the
    co-simulation: while it runs, one computes the ideal-mode runs the overlay
    needs, and both import matplotlib; after it, each draws half of the
    figures. Without ``fork``, with one CPU, or in a daemon worker (which may
    not have children) everything is done here, after the run. The figures are
    the same either way."""

    #: the figures of each worker (the overlay's worker computes the ideal runs),
    #: about the same drawing time each (the overlay is the costliest figure)
    SPLIT = (("overlay", "errors"), ("path", "estimates", "voltages"))

    def __init__(self, sc, cases, controller, duration, ideal: bool):
        import multiprocessing as mp
        from .runner import available_cpus
        self.ideal_args = (sc, list(cases), controller, duration) if ideal else None
        self.workers = []                  # (names, process, connection)
        if available_cpus() < 2 or "fork" not in mp.get_all_start_methods() or \
                mp.current_process().daemon:
            return
        ctx = mp.get_context("fork")
        for names in self.SPLIT:
            conn, child = ctx.Pipe()
            proc = ctx.Process(target=_figure_child,
                               args=(child, names,
                                     self.ideal_args if "overlay" in names else None,
                                     [conn] + [c for _, _, c in self.workers]),
                               daemon=True, name="omnisopc-figures")
            proc.start()
            child.close()
            self.workers.append((names, proc, conn))

    def draw(self, done, out_dir, titles, u_max) -> list[Path]:
        """Draw every figure of ``done`` (the telemetry of the cases) into ``out_dir``;
        ``titles``: of the run's figures and of the overlay."""
        if not self.workers:
            ideal_tels = _ideal_runs(*self.ideal_args) if self.ideal_args else None
            return _draw(sum(self.SPLIT, ()), done, ideal_tels, out_dir, titles, u_max)
        workers, self.workers = self.workers, []
        for _, proc, conn in workers:
            try:
                conn.send((done, out_dir, titles, u_max))
            except OSError:
                pass                       # it ended already: its answer says why
        files, failed = [], []
        for names, proc, conn in workers:
            try:
                ok, value = conn.recv()
            except EOFError:
                ok, value = False, f"it ended with exit code {proc.exitcode}"
            finally:
                conn.close()
                proc.join()
            if ok:
                files += value
            else:
                failed.append((names, value))
        for names, why in failed:          # drawn here instead, the same figures
            print(f"omnisopc run: the figure worker failed ({why}); drawing "
                  f"{', '.join(names)} here", file=sys.stderr)
            ideal = "overlay" in names and self.ideal_args
            files += _draw(names, done, _ideal_runs(*self.ideal_args) if ideal else None,
                           out_dir, titles, u_max)
        return files

    def cancel(self):
        workers, self.workers = self.workers, []
        for _, proc, conn in workers:
            proc.terminate()
            proc.join()
            conn.close()


def _replay_args(args):
    """``run --replay RUN_DIR``: the recorded run's scenario, options and frames."""
    import json
    from .pc_link import RECORD_NAME, Replay, read_record
    d = Path(args.replay)
    if args.scenario is not None:
        raise UserError(f"--replay takes the scenario from the run folder, got a scenario "
                        f"{args.scenario!r} as well")
    try:
        opts = json.loads((d / "metrics.json").read_text(encoding="utf-8"))["provenance"][
            "options"]
        kw = dict(controller=opts["controller"], backend=opts["backend"],
                  clock_hz=opts["clock_hz"], control_hz=opts["control_hz"],
                  qep=opts.get("qep"), duration=opts["duration"], seed=opts["seed"],
                  cases=opts.get("case_indices"), firmware=opts.get("control_code", "python"),
                  token_sha256=opts["link"]["link_token_sha256"])
    except (OSError, ValueError, KeyError, TypeError):
        raise UserError(f"--replay {str(d)!r}: expected the folder of a run with the link "
                        f"(metrics.json with provenance.options.link, {RECORD_NAME})") from None
    if not (d / "scenario.toml").is_file():
        raise UserError(f"--replay {str(d)!r}: no scenario.toml in it")
    frames = [(c, f) for k, c, f in read_record(d / RECORD_NAME) if k == "rx"]
    return dict(kw, scenario=str(d / "scenario.toml"), link=Replay(frames),
                out=args.out or Path(str(d).rstrip("/") + "-replay"))


def _cmd(args) -> int:
    if args.replay is not None:
        for flag in ("listen", "token"):
            if getattr(args, flag) is not None:
                raise UserError(f"--replay replays a recorded run: --{flag} makes no sense "
                                "with it")
        kw = _replay_args(args)
    else:
        if args.scenario is None:
            raise UserError("the following arguments are required: scenario "
                            "(or --replay RUN_DIR)")
        link = None
        if args.token is not None and args.listen is None:
            raise UserError("--token is checked at the hello of a --listen run; give "
                            "--listen HOST:PORT as well")
        if args.listen is not None:
            from .pc_link import LISTENING, TcpBridge, parse_listen
            host, port = parse_listen(args.listen, args.token)
            link = TcpBridge(host, port, realtime=args.realtime, wait_client=args.wait_client,
                             on_listen=lambda a: print(f"{LISTENING}{a[0]}:{a[1]}",
                                                       file=sys.stderr, flush=True))
        elif args.realtime or args.wait_client is not None:
            raise UserError("--realtime and --wait-client pace a --listen run; give "
                            "--listen HOST:PORT as well")
        kw = dict(scenario=args.scenario, controller=args.controller, backend=args.backend,
                  clock_hz=args.clock_hz, control_hz=args.control_hz, qep=args.qep,
                  duration=args.duration,
                  seed=args.seed, out=args.out, firmware=args.firmware, link=link,
                  token=args.token)
    scenario = kw.pop("scenario")
    try:
        res = run_cosim(scenario, waves=args.waves, ideal=not args.no_ideal,
                        progress=not args.quiet, profile=args.profile,
                        image=IMAGE_CHOICES[args.image], **kw)
    finally:
        if kw["link"] is not None:
            kw["link"].close()
    m = res.metrics
    w = m.get("whole", {})
    steady = m.get("steady", {}).get("rms_pos_err")
    steady = "n/a (run shorter than steady_from)" if steady is None else f"{steady:.4f} m"
    rtf = (m.get("real_time_factor") or [None])[0]
    cpu = (m.get("cpu_load_percent") or [None])[0]
    print(f"{res.out_dir}: backend {m['backend']}, rms pos err {w.get('rms_pos_err', 0):.4f} m "
          f"(steady {steady}), peak |U| {m.get('peak_abs_U', 0):.1f} V, "
          f"CPU load {cpu:.1f} %, real-time factor {rtf:.3f}x, wall {m['wall_time_s']:.1f} s")
    if res.profile is not None:
        print(f"{res.profile}\n(every function: {res.out_dir}/profile.txt, profile.pstats)")
    return 0


def add_parser(subparsers):
    p = subparsers.add_parser("run", help="closed-loop co-simulation through the hardware",
                              description=__doc__,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("scenario", nargs="?", default=None,
                   help="scenario path or shipped name (e.g. limacon); none with --replay")
    p.add_argument("--controller", choices=CONTROLLER_NAMES, default=None,
                   help="controller (default: the scenario's)")
    p.add_argument("--backend", choices=sorted(BACKENDS), default="model",
                   help="hardware backend (default: model)")
    p.add_argument("--firmware", choices=FIRMWARES, default=None,
                   help="what computes the firmware's control job: its C build (firmware/c/, "
                        "single precision, what the cost model measured) or the Python "
                        f"model of it in double precision (default: {DEFAULT_FIRMWARE} for a "
                        "law the C has, else python)")
    p.add_argument("--image", choices=sorted(IMAGE_CHOICES), default="auto",
                   help="run the started firmware as its compiled image (firmware/c/image.c: "
                        "the same cycles, transfers and telemetry as the Python App and "
                        "kernel, several times faster): auto where it can (the C firmware, "
                        "no supervision, no link), on (an error where it cannot), off "
                        "(the Python App and kernel)")
    p.add_argument("--clock-hz", type=positive_int, default=None,
                   help="FPGA clock, Hz (default: the scenario's, 50 MHz)")
    p.add_argument("--control-hz", type=positive_int, default=None,
                   help="control/OS tick rate, Hz (default: the scenario's)")
    p.add_argument("--qep", choices=sorted(QEP_BLOCKS), default=None,
                   help="the QEP block: channel (a datapath per channel, hdl.qep) or tdm (one "
                        "time-multiplexed datapath, hdl.qep_tdm: a third of the logic, reads "
                        "wait for their channel); default: the scenario's hardware.qep.tdm")
    p.add_argument("--duration", type=seconds, default=None, help="simulated time, s")
    p.add_argument("--seed", type=nonneg_int, default=0, help="seed (encoder phases)")
    p.add_argument("--out", type=out_folder, default=None, help="run folder")
    p.add_argument("--waves", type=window, default=None, metavar="T0:T1",
                   help="write waves.vcd of this window (s, inside the run) into the run "
                        "folder: encoder pins, DAC pins, IRQ, bus transfers, motor voltages "
                        "(GTKWave)")
    p.add_argument("--no-ideal", action="store_true",
                   help="do not run the ideal mode for the overlay plots")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    p.add_argument("--profile", action="store_true",
                   help="run the loop under cProfile: where the host's time goes, by part "
                        "(native engine, C firmware, Python firmware, ...), into the run "
                        "folder's profile.txt and profile.pstats (slower while it runs; "
                        "the firmware image and the engine it calls are one C call, so "
                        "with --image off for the split)")
    g = p.add_argument_group("the PC link (docs/pc_link.md)")
    g.add_argument("--listen", default=None, metavar="HOST:PORT",
                   help="serve the firmware's link as a TCP endpoint (one client at a time; "
                        "port 0: any free port, printed on stderr). Loopback only unless "
                        "--token is given. The frames delivered are recorded in "
                        "link.jsonl of the run folder")
    g.add_argument("--token", default=None,
                   help="the token a client's hello must carry (needed to bind a "
                        "non-loopback address)")
    g.add_argument("--realtime", action="store_true",
                   help="pace the simulation to the wall clock when it runs faster than "
                        "real time (default: as fast as possible)")
    g.add_argument("--wait-client", type=seconds, default=None, metavar="S",
                   help="wait up to S seconds for a client before the simulation starts")
    g.add_argument("--replay", default=None, metavar="RUN_DIR",
                   help="reproduce a --listen run bit for bit with no client: its scenario, "
                        "options and frames (at their recorded cycles) from RUN_DIR; "
                        "the run folder defaults to RUN_DIR-replay")
    p.set_defaults(func=_cmd)
    return p
