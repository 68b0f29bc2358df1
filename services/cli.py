"""The ``jitterloop`` command line."""

from __future__ import annotations

import argparse
import importlib
import sys
import time
from pathlib import Path

__all__ = ["main", "build_parser"]


class CliError(Exception):
    """A user error: printed as one line, exit status 2."""


#: Modules that add subcommands, with the commands each adds: each has
#: ``register(subparsers)`` that adds its parsers with
#: ``set_defaults(func=...)``; a ``func`` raises :class:`CliError` (or a
#: ``ValueError``) for user errors. Only the module of the command being run
#: is imported (a service process starts in a fraction of a second); ``--help``
#: imports them all.
_REGISTRARS: dict[str, tuple[str, ...]] = {
    "jitterloop.services.cli_diagnose": ("diagnose", "make-cases"),
    "jitterloop.services.cli_sweep": ("sweep",),
    "jitterloop.services.cli_report": ("report",),
    "jitterloop.services.cli_record": ("view", "analyze"),
    "jitterloop.services.cli_sensitivity": ("sensitivity",),
    "jitterloop.services.cli_chaos": ("chaos",),
}
_CORE_COMMANDS = ("reproduce", "run", "service", "bench", "keygen")


def _default_out(kind: str) -> Path:
    return Path("runs") / f"{kind}-{time.strftime('%Y%m%d-%H%M%S')}"


def _fresh_dir(path: Path) -> Path:
    if path.exists() and any(path.iterdir()):
        raise CliError(f"output folder {path} exists and is not empty: choose another --out (nothing was overwritten)")
    return path


def _cmd_reproduce(args) -> int:
    from jitterloop.analysis.report import load_runs, write_report

    from jitterloop.services.reproduce import reproduce

    if args.seeds < 1:
        raise CliError(f"--seeds: expected a positive number of seeds, got {args.seeds}")
    if args.transport == "zenoh" and args.no_record:
        raise CliError("--no-record: the zenoh transport always records (its numbers are read from the recordings)")
    out = _fresh_dir(args.out or _default_out("reproduce"))
    t0 = time.perf_counter()
    report = reproduce(args.seeds, out, jobs=args.jobs, progress=not args.quiet, transport=args.transport,
                       record=not args.no_record, rrd_all=args.rrd_all)
    t_runs = time.perf_counter() - t0
    print(report["summary_text"])
    print(f"\n{len(report['runs'])} runs ({args.transport}) in {t_runs:.1f} s; report: {out / 'report.json'}")
    if not args.no_report and not args.no_record:
        logs = load_runs(out, select=lambda row: int(row["seed"]) == 0)
        rep = write_report(out, logs, figure_seed=0, provenance=f"{len(logs)} runs (seed 0) read from their recordings")
        print(f"Markdown report: {rep.markdown} ({len(rep.figures)} figures) in {time.perf_counter() - t0 - t_runs:.1f} s")
    return 0


def _cmd_run(args) -> int:
    import json

    from jitterloop.analysis.metrics import run_metrics
    from jitterloop.analysis.recording import read_recording, runlogs

    from jitterloop.analysis.timing import wall_clock_timing
    from jitterloop.services.experiment import Scenario
    from jitterloop.services.launcher import run_stacks

    if not args.speed > 0:
        raise CliError(f"--speed: expected a number > 0, got {args.speed}")
    if args.shared_bus:
        return _run_shared_bus(args)
    scenario = Scenario(args.plant, args.delay, args.model, args.seed, n_samples=args.samples,
                        delay_file=args.delay_file, bitrate=args.bitrate)
    scenario.profile()  # a bad delay profile fails here, before any service starts
    out = _fresh_dir(args.out or _default_out("run"))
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


def _run_shared_bus(args) -> int:
    import json

    import numpy as np

    from jitterloop.analysis.metrics import run_metrics

    from jitterloop.services.experiment import Scenario
    from jitterloop.services.recording import RecordingWriter
    from jitterloop.services.service import recording_metadata
    from jitterloop.services.shared_bus import DEFAULT_BACKGROUND, run_shared_bus

    if args.clock != "virtual":
        raise CliError("--shared-bus runs in process on the virtual clock (drop --clock wall)")
    loops = [Scenario("first", args.delay, args.model, args.seed, n_samples=args.samples, loop="l1",
                      bitrate=args.bitrate, delay_file=args.delay_file),
             Scenario("second", args.delay, args.model, args.seed, n_samples=args.samples, loop="l2",
                      bitrate=args.bitrate, delay_file=args.delay_file)]
    for sc in loops:
        sc.profile()
    out = _fresh_dir(args.out or _default_out("run"))
    (out / "recordings").mkdir(parents=True)
    meta = recording_metadata(loops[0], 0, "virtual", 1.0)
    meta["loops"] = {sc.loop: {"plant": sc.plant, "h": sc.period, "order": sc.preset.plant.order} for sc in loops}
    mcap = out / "recordings" / "shared-bus.mcap"
    with RecordingWriter(mcap, mcap.with_suffix(".rrd"), meta) as writer:
        run = run_shared_bus(loops, DEFAULT_BACKGROUND, bitrate=args.bitrate, seed=args.seed, on_telemetry=writer.add)
    summary = {"recording": str(mcap), "bus": dict(run.stats), "loops": {}}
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


def _cmd_keygen(args) -> int:
    from jitterloop.services.access_control import write_credentials, write_key_file
    from jitterloop.services.service_config import SERVICES

    args.dir.mkdir(parents=True, exist_ok=True)
    key, users = args.dir / "jitterloop.key", args.dir / "users.txt"
    for f in (key, users):
        if f.exists():
            raise CliError(f"{f} exists: nothing was overwritten (remove it to make a new one)")
    write_key_file(key)
    write_credentials(users, SERVICES)
    print(f"SecOC key: {key}\nZenoh credentials (one login per service): {users}\n"
          f"Name them in the service config: [security] secoc = true, key_file = ..., credentials = ...")
    return 0


def _cmd_service(args) -> int:
    from jitterloop.services.service import run_service
    from jitterloop.services.service_config import load_service_config

    config = load_service_config(args.config)
    return run_service(args.name, config)


def _cmd_bench(args) -> int:
    from jitterloop.services.bench import run_benchmarks

    run_benchmarks(quick=args.quick, only=args.only, out=args.json)
    return 0


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The ``jitterloop`` parser; with ``command``, only what that command needs."""
    parser = argparse.ArgumentParser(
        prog="jitterloop",
        description=(
            "Networked control under timing uncertainty: the adaptive pole-placement loop of "
            "'Improving the control performance of a real-time distributed control system under "
            "variable sampling to actuation delay', run, recorded and analysed."
        ),
    )
    from jitterloop import __version__

    parser.add_argument("--version", action="version", version=f"jitterloop {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    p = sub.add_parser(
        "reproduce",
        help="run the paper's 16 experiments over many seeds and print Tables 1-5 beside the paper's",
        description=(
            "Run 2 plants x 4 delay sequences (ref, rd75, rd100, gam) x 2 models over N seeds as Zenoh "
            "services (or in process), record every run (OUT/recordings/*.mcap and *.rrd), write "
            "OUT/report.json, print the paper's Tables 1-5 beside ours (median and min-max over seeds) "
            "and write OUT/report.md with figures 3-12 and box plots."
        ),
    )
    p.add_argument("--seeds", type=int, default=20, help="number of seeds, 0..N-1 (default 20)")
    p.add_argument("--out", type=Path, default=None, help="output folder (default runs/reproduce-TIMESTAMP); must be new or empty")
    p.add_argument(
        "--transport", choices=("zenoh", "inproc"), default="zenoh",
        help="how the nodes talk: zenoh = each node and the recorder its own process over Zenoh, virtual clock "
             "(default); inproc = one process, direct calls (same numbers, faster)",
    )
    p.add_argument("--no-record", action="store_true", help="inproc only: write no recordings (and no Markdown report)")
    p.add_argument("--rrd-all", action="store_true",
                   help="inproc only: a Rerun .rrd for every run (default: for seed 0; every run has its MCAP)")
    p.add_argument("--no-report", action="store_true", help="skip the Markdown report and figures at the end")
    p.add_argument("--jobs", type=int, default=None, help="parallel workers or service stacks (default: one per core)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_reproduce)

    p = sub.add_parser(
        "run",
        help="run one experiment as Zenoh services on a virtual or a wall clock, recorded",
        description=(
            "Run one scenario of the loop with every node and the recorder in its own process over Zenoh. "
            "--clock wall puts the nodes on real timers scaled by --speed (10: the 232 s first-order test in "
            "about 23 s), so OS and Zenoh timing lands in the recording; the summary adds sampling jitter and "
            "frame-delivery error (p50/p99, wall-clock ms). Writes OUT/recordings/*.mcap|.rrd and OUT/run.json."
        ),
    )
    p.add_argument("--plant", choices=("first", "second"), default="first", help="plant preset (default first)")
    p.add_argument("--delay", default="ref", help="delay profile: ref, rd75, rd100, gam, file (default ref)")
    p.add_argument("--delay-file", default=None, help="CSV with a 'tau' column (seconds) for --delay file")
    p.add_argument("--model", type=int, choices=(1, 2), default=1, help="1: ignores the delay; 2: fractional dead-time")
    p.add_argument("--seed", type=int, default=0, help="seed of the delay sequence (default 0)")
    p.add_argument("--samples", type=int, default=83, help="number of samples (default 83)")
    p.add_argument("--bitrate", type=int, default=500_000, help="CAN bitrate: 125000, 250000, 500000 or 1000000")
    p.add_argument("--clock", choices=("virtual", "wall"), default="virtual", help="virtual (default) or wall")
    p.add_argument("--speed", type=float, default=1.0, help="wall clock: simulated seconds per wall second (default 1)")
    p.add_argument("--out", type=Path, default=None, help="output folder (default runs/run-TIMESTAMP)")
    p.add_argument("--shared-bus", action="store_true",
                   help="the first- and second-order loops on one bus with background traffic (in process), "
                        "both recorded in one file")
    p.set_defaults(func=_cmd_run)

    p = sub.add_parser(
        "keygen",
        help="write a fresh SecOC key and Zenoh credentials for a deployment",
        description="Write DIR/jitterloop.key (the SecOC MAC key) and DIR/users.txt (one Zenoh login per "
                    "service, random passwords), mode 0600; never overwrites.",
    )
    p.add_argument("dir", type=Path, help="folder for the two files")
    p.set_defaults(func=_cmd_keygen)

    from jitterloop.services.service_config import SERVICES

    p = sub.add_parser(
        "service",
        help="run one service (router, sensor, bus, controller, actuator, plant, recorder, coordinator) in this process",
        description=(
            "Start one service of the distributed loop on its own Zenoh session, configured by a TOML file "
            "(see services/service_config.py and compose.yaml). Node services serve runs until the "
            "coordinator ends the campaign; the coordinator runs the file's [run] scenarios."
        ),
    )
    p.add_argument("name", choices=SERVICES, help="which service")
    p.add_argument("--config", required=True, type=Path, help="service configuration file (TOML)")
    p.set_defaults(func=_cmd_service)

    p = sub.add_parser(
        "bench", help="benchmarks: medians and ratios against the in-process baseline",
        description="Measure speed (medians over repetitions; distributed runs also as a ratio to in process). "
                    "Benchmarks: run, inproc100, zenoh1, wall, analyze, sweep, diagnose.",
    )
    p.add_argument("--quick", action="store_true", help="fewer repetitions and smaller sizes (a smoke run)")
    p.add_argument("--only", nargs="+", metavar="NAME", help="run only these benchmarks")
    p.add_argument("--json", type=Path, default=None, help="also write the results to this JSON file")
    p.set_defaults(func=_cmd_bench)

    owners = [m for m, cmds in _REGISTRARS.items() if command in cmds]
    if command in _CORE_COMMANDS:
        owners = []
    elif not owners:
        owners = list(_REGISTRARS)
    for module_name in owners:
        importlib.import_module(module_name).register(sub)
    return parser


def main(argv=None) -> int:
    """Entry point of the ``jitterloop`` console script; returns the exit status."""
    argv = sys.argv[1:] if argv is None else list(argv)
    command = next((a for a in argv if not a.startswith("-")), None)
    args = build_parser(command).parse_args(argv)
    try:
        return args.func(args)
    except (CliError, ValueError, OSError) as exc:
        print(f"jitterloop {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"jitterloop {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
