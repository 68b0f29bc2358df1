"""``jitterloop chaos SCENARIO``: run the loop under injected faults and report.

In-process scenarios (virtual time, deterministic) come from
:data:`jitterloop.services.studies.chaos.SCENARIOS`; ``kill9`` runs the services as processes on
the wall clock and kills one with SIGKILL mid-run (``--service``). The report
(faults injected, faults detected, samples lost, maximum deviation of ``y``
from the fault-free run) is printed and written to ``OUT/chaos-SCENARIO.json``.
"""

from __future__ import annotations

import json
from pathlib import Path

from jitterloop.plant.delays import DELAY_PROFILES, profiles_help

__all__ = ["register", "SCENARIO_NAMES"]


def _cmd_chaos(args) -> int:
    from jitterloop.services.studies.chaos import SCENARIOS, chaos_plan, run_chaos, run_kill9, kill9_report
    from jitterloop.services.loop.scenario import Scenario

    scenario = Scenario(args.plant, args.delay, args.model, args.seed)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    target = out / f"chaos-{args.scenario}.json"
    if target.exists():
        raise ValueError(f"{target} exists: choose another --out (nothing was overwritten)")
    if args.scenario == "kill9":
        from dataclasses import replace

        work = out / "kill9"
        if work.exists():
            raise ValueError(f"{work} exists: choose another --out (nothing was overwritten)")
        scenario = replace(scenario, plant="second" if args.plant == "first" and not args.keep_plant else args.plant,
                           n_samples=args.samples)
        res = run_kill9(scenario, args.service, args.kill_after, work, speed=args.speed)
        report = kill9_report(scenario, res)
        text = "\n".join(f"  {k}: {v}" for k, v in report.items())
        print(f"chaos scenario kill9 ({args.service}):\n{text}")
    else:
        if args.scenario not in SCENARIOS:
            chaos_plan(args.scenario)  # raises, listing the valid names
        rep = run_chaos(args.scenario, scenario)
        report = rep.to_json()
        print(rep.text())
    target.write_text(json.dumps(report, indent=2, sort_keys=True, default=str) + "\n")
    print(f"report: {target}")
    return 0


#: The names of :data:`jitterloop.services.studies.chaos.SCENARIOS`, for the help without importing the
#: study (a test keeps them equal).
SCENARIO_NAMES = ("loss", "forge", "replay", "garbage", "kill-controller", "kill-controller-no-checkpoint", "all",
                  "forge-no-secoc", "replay-no-secoc")


def register(subparsers) -> None:
    """Add ``chaos`` to the ``jitterloop`` parser."""
    p = subparsers.add_parser(
        "chaos", help="run the loop while injecting faults and report what was detected and what it cost",
        description="Scenarios: " + ", ".join(SCENARIO_NAMES) + ", kill9 (processes, wall clock, SIGKILL of --service).",
    )
    p.add_argument("scenario", help="chaos scenario name (an unknown name lists the valid ones)")
    p.add_argument("--plant", default="first", help="plant preset (default first; kill9 uses second unless --keep-plant)")
    p.add_argument("--keep-plant", action="store_true", help="kill9: keep --plant")
    p.add_argument("--delay", default="ref", choices=tuple(DELAY_PROFILES), metavar="PROFILE",
                   help="delay profile (default ref): " + profiles_help())
    p.add_argument("--model", type=int, default=2, choices=(1, 2))
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="runs/chaos", help="folder for the report (default runs/chaos)")
    p.add_argument("--service", default="controller", help="kill9: which service to kill (default controller)")
    p.add_argument("--kill-after", type=float, default=11.0,
                   help="kill9: wall seconds after the start (default 11: sample 33 of the second-order plant, just after a reference step)")
    p.add_argument("--samples", type=int, default=60, help="kill9: samples in the run (default 60)")
    p.add_argument("--speed", type=float, default=1.0, help="kill9: wall-clock speed (default 1)")
    p.set_defaults(func=_cmd_chaos)
