"""``jitterloop run``: one experiment as Zenoh services on a virtual or a wall clock, recorded."""

from __future__ import annotations

import time
from pathlib import Path

from jitterloop.services.cli.common import CliError, default_out, fresh_dir

from jitterloop.plant.delays import DELAY_PROFILES, profiles_help
from jitterloop.plant.paper import N_SAMPLES

__all__ = ["register", "scenario_loops"]


def _cmd_run(args) -> int:
    import json

    from jitterloop.analysis.metrics import run_metrics
    from jitterloop.analysis.recording import read_recording, runlogs

    from jitterloop.analysis.timing import wall_clock_timing
    from jitterloop.services.loop.scenario import Scenario
    from jitterloop.services.deploy.launcher import run_stacks

    if not args.speed > 0:
        raise CliError(f"--speed: expected a number > 0, got {args.speed}")
    if args.scenario is not None:
        loops = scenario_loops(args)  # validated: a bad file fails here, before any service starts
        if len(loops) > 1:
            return _run_shared_bus(args, loops)
        scenario = loops[0]
    elif args.shared_bus:
        return _run_shared_bus(args)
    else:
        scenario = Scenario(args.plant or "first", args.delay or "ref", args.model or 1,
                            0 if args.seed is None else args.seed,
                            n_samples=N_SAMPLES if args.samples is None else args.samples,
                            delay_file=args.delay_file, bitrate=args.bitrate or 500_000)
        scenario.profile()  # a bad delay profile fails here, before any service starts
    out = fresh_dir(args.out or default_out("run"))
    sim = scenario.n_samples * scenario.period
    if args.clock == "wall":
        print(f"wall clock at {args.speed:g}x: {sim:.1f} s of plant time in about {sim / args.speed:.1f} s", flush=True)
    t0 = time.perf_counter()
    done = run_stacks([scenario], out / "recordings", out / "services", jobs=1, clock=args.clock, speed=args.speed)
    mcap = Path(done[0][2]["mcap"])
    log = runlogs(read_recording(mcap))
    m = run_metrics(log, scenario.preset)
    summary = {"recording": str(mcap), "ise": m.ise, "ise_continuous": m.ise_continuous, "diverged": m.diverged,
               "params": m.params, "wall_s": time.perf_counter() - t0}
    if args.clock == "wall":
        summary["timing"] = wall_clock_timing(mcap, args.speed)
    (out / "run.json").write_text(json.dumps(summary, indent=1))
    print(json.dumps(summary, indent=1))
    return 0


def scenario_loops(args) -> tuple:
    """The loops of ``--scenario FILE``, with ``--delay``, ``--model``, ``--seed``, ``--samples``, ``--bitrate``
    given on the command line replacing the file's; validated (a :class:`ScenarioError` names the field)."""
    from dataclasses import replace

    from jitterloop.services.loop.scenario_file import validate_loops
    from jitterloop.services.studies.scenarios import load_scenario

    if getattr(args, "plant", None) is not None:
        raise CliError("--plant: the plant comes from --scenario (give one or the other)")
    sf = load_scenario(args.scenario)
    over = {k: v for k, v in (("delay", getattr(args, "delay", None)), ("model", getattr(args, "model", None)),
                              ("seed", getattr(args, "seed", None)), ("n_samples", getattr(args, "samples", None)),
                              ("bitrate", getattr(args, "bitrate", None)),
                              ("delay_file", getattr(args, "delay_file", None))) if v is not None}
    if "delay" in over:  # another profile: the file's profile parameters and delays do not carry over
        over.update(delay_params=(), delay_values=None)
    loops = tuple(replace(sc, **over) for sc in sf.loops) if over else sf.loops
    if over:
        validate_loops(loops, f"{args.scenario} (with the command line's {', '.join(over)})")
    return loops


def _run_shared_bus(args, loops=None) -> int:
    import json

    import numpy as np

    from jitterloop.analysis.metrics import run_metrics

    from jitterloop.services.loop.scenario import Scenario
    from jitterloop.services.runtime.recording import RecordingWriter
    from jitterloop.services.deploy.service import recording_metadata
    from jitterloop.services.studies.shared_bus import DEFAULT_BACKGROUND, run_shared_bus

    from jitterloop.services.loop.scenario import background_sources
    from jitterloop.services.loop.scenario_file import scenario_toml

    if loops is None and args.clock != "virtual":
        raise CliError("--shared-bus runs in process on the virtual clock (drop --clock wall, or give --scenario)")
    if loops is None:
        kw = dict(delay=args.delay or "ref", model=args.model or 1, seed=0 if args.seed is None else args.seed,
                  n_samples=N_SAMPLES if args.samples is None else args.samples, bitrate=args.bitrate or 500_000,
                  delay_file=args.delay_file)
        loops = [Scenario("first", loop="l1", **kw), Scenario("second", loop="l2", **kw)]
        for sc in loops:
            sc.profile()
        background, ber, bitrate, seed = DEFAULT_BACKGROUND, 0.0, kw["bitrate"], kw["seed"]
    else:
        background, ber = background_sources(loops[0]), loops[0].bit_error_rate
        bitrate, seed = loops[0].bitrate, loops[0].seed
    out = fresh_dir(args.out or default_out("run"))
    if args.scenario is not None:  # Zenoh services, each node its own process
        mcap, run = _shared_over_zenoh(loops, args, out)
        return _shared_summary(out, mcap, run, loops, "zenoh", args.clock)
    (out / "recordings").mkdir(parents=True)
    meta = recording_metadata(loops[0], 0, "virtual", 1.0)
    meta["loops"] = {sc.loop: {"plant": sc.plant, "h": sc.period, "order": sc.preset.plant.order,
                               "scenario": sc.to_dict(), "delay_profile": sc.profile().spec()} for sc in loops}
    meta["scenario_file"] = scenario_toml(loops)
    mcap = out / "recordings" / "shared-bus.mcap"
    with RecordingWriter(mcap, mcap.with_suffix(".rrd"), meta) as writer:
        run = run_shared_bus(loops, background, ber, bitrate=bitrate, seed=seed, on_telemetry=writer.add)
    return _shared_summary(out, mcap, run, loops, "inproc", "virtual")


def _shared_summary(out, mcap, run, loops, transport, clock) -> int:
    import json

    import numpy as np

    from jitterloop.analysis.metrics import run_metrics

    summary = {"recording": str(mcap), "transport": transport, "clock": clock, "bus": dict(run.stats), "loops": {}}
    for sc in loops:
        log = run[sc.loop]
        m = run_metrics(log, sc.preset)
        injected = sc.profile().sequence(sc.n_samples, sc.seed)
        mac = log.tau - injected[: log.tau.size]
        summary["loops"][sc.loop] = {
            "plant": sc.plant, "ise": m.ise, "diverged": m.diverged, "params": m.params,
            "mac_delay_mean_ms": float(np.nanmean(mac) * 1e3), "mac_delay_max_ms": float(np.nanmax(mac) * 1e3),
        }
    (out / "run.json").write_text(json.dumps(summary, indent=1))
    print(json.dumps(summary, indent=1))
    return 0


def _shared_over_zenoh(loops, args, out):
    """Several loops on one bus as Zenoh services, one process a node (the bus, four a loop) and the recorder:
    the recording's path and a SharedBusRun read back from it."""
    from types import MappingProxyType

    from jitterloop.analysis.recording import read_recording
    from jitterloop.analysis.runlog import runlog_from_telemetry
    from jitterloop.services.deploy.launcher import run_stack
    from jitterloop.services.loop.scenario_file import scenario_toml
    from jitterloop.services.studies.shared_bus import SharedBusRun

    loops = tuple(loops)
    (out / "services").mkdir(parents=True, exist_ok=True)
    shared_file = out / "services" / "scenario.toml"  # the loops as the hosts build them (options applied)
    shared_file.write_text(scenario_toml(loops))
    res = run_stack([(0, loops)], out / "recordings", out / "services", "shared", args.clock, args.speed,
                    shared_file=shared_file)
    mcap = Path(res.runs[0][2]["mcap"])
    tel = read_recording(mcap).records
    logs = {sc.loop: runlog_from_telemetry([(n, r) for n, r in tel if n.startswith(f"{sc.loop}_")], h=sc.period)
            for sc in loops}
    bus = tuple(r for n, r in tel if n == "bus")
    frames = [r for r in bus if r.get("ch") == "bus"]
    stats = {"delivered": len(frames), "errors": sum(1 for r in bus if r.get("ch") == "bus_error")}
    return mcap, SharedBusRun(MappingProxyType(logs), bus, MappingProxyType(stats),
                              max(sc.n_samples * sc.period for sc in loops))


def register(subparsers) -> None:
    """Add ``jitterloop run``."""
    p = subparsers.add_parser(
        "run",
        help="run one experiment as Zenoh services on a virtual or a wall clock, recorded",
        description=(
            "Run one scenario of the loop with every node and the recorder in its own process over Zenoh. "
            "--clock wall puts the nodes on real timers scaled by --speed (10: the 232 s first-order test in "
            "about 23 s), so OS and Zenoh timing lands in the recording; the summary adds sampling jitter and "
            "frame-delivery error (p50/p99, wall-clock ms). Writes OUT/recordings/*.mcap|.rrd and OUT/run.json."
        ),
    )
    p.add_argument("--scenario", type=Path, default=None, metavar="FILE",
                   help="a scenario file (docs/scenarios.md) or the name of a shipped one (dc-motor, servo...): "
                        "any plant, controller, delay and network, one loop or several on one bus; the options "
                        "below, when given, replace the file's")
    p.add_argument("--plant", choices=("first", "second"), default=None, help="plant preset (default first)")
    p.add_argument("--delay", default=None, choices=tuple(DELAY_PROFILES), metavar="PROFILE",
                   help="delay profile (default ref): " + profiles_help())
    p.add_argument("--delay-file", default=None, help="CSV with a 'tau' column (seconds) for --delay file")
    p.add_argument("--model", type=int, choices=(1, 2), default=None, help="1 (default): ignores the delay; 2: fractional dead-time")
    p.add_argument("--seed", type=int, default=None, help="seed of the delay sequence (default 0)")
    p.add_argument("--samples", type=int, default=None, help=f"number of samples (default {N_SAMPLES})")
    p.add_argument("--bitrate", type=int, default=None, help="CAN bitrate: 125000, 250000, 500000 (default) or 1000000")
    p.add_argument("--clock", choices=("virtual", "wall"), default="virtual", help="virtual (default) or wall")
    p.add_argument("--speed", type=float, default=1.0, help="wall clock: simulated seconds per wall second (default 1)")
    p.add_argument("--out", type=Path, default=None, help="output folder (default runs/run-TIMESTAMP)")
    p.add_argument("--shared-bus", action="store_true",
                   help="the first- and second-order loops on one bus with background traffic (in process), "
                        "both recorded in one file")
    p.set_defaults(func=_cmd_run)
