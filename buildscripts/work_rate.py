#!/usr/bin/env python3
"""The CPU cost of one particle evaluation, the unit of the FMU's work budget
(docs/fmi-interface.md "The bounds of a call"): steps too heavy for the
default workBudget, each refused once the budget is used up, so that the
budget divided by the CPU time of the call is the cost per evaluation; for
several solvers, resolutions and parameters at the ends of their ranges.

    .venv/bin/python buildscripts/work_rate.py [--fmu dist/ACLFiber_fmi2.fmu]

Prints one line per case: the call's CPU time, its outcome and the
microseconds per evaluation (only for calls refused by the work budget).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "python"))

from aclfiber import fmu as fmu_mod  # noqa: E402
from aclfiber.trajectory import load_trajectory  # noqa: E402

SPECIMEN = REPO / "data" / "specimens" / "human_lenhart2015"

# (name, parameters, step h, the pose reached: row of passive_flexion)
CASES = [
    ("quasistatic, 2560 particles", {"particlesPerFiber": 2560}, 0.01, 100),
    ("quasistatic, 320 particles", {"particlesPerFiber": 320}, 0.01, 200),
    ("implicit, h = 1000 s", {"solver": "implicit"}, 1000.0, 200),
    ("backwardEuler, h = 10 s", {"solver": "backwardEuler"}, 10.0, 200),
    ("implicit, damping 1e9", {"solver": "implicit", "damping": 1e9}, 0.01, 1),
    (
        "implicit, interFiberViscosity 1e9",
        {"solver": "implicit", "interFiberViscosity": 1e9},
        0.01,
        1,
    ),
    ("explicit, h = 0.2 s", {"solver": "explicit"}, 0.2, 20),
]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--fmu", default=str(REPO / "dist" / "ACLFiber_fmi2.fmu"))
    args = ap.parse_args(argv)
    poses = load_trajectory(SPECIMEN, "passive_flexion").pose_vectors()
    rates = []
    for name, params, h, row in CASES:
        with fmu_mod.open_fmu(args.fmu, parameters=params, inputs=poses[0]) as f:
            budget = f.get_parameters()["workBudget"]
            f.set_inputs(poses[row])
            c0 = time.process_time()
            try:
                f.do_step(0.0, h)
                outcome = "solved"
            except fmu_mod.FMUError as e:
                outcome = str(e).split(": ")[-1][:60]
            cpu = time.process_time() - c0
        by_budget = any("work budget of the call used up" in m for m in f.messages)
        rate = f"{1e6 * cpu / budget:.2f} us per evaluation" if by_budget else ""
        if by_budget:
            rates.append(cpu / budget)
        print(f"{name:38s} {cpu:6.2f} s of CPU  {rate:24s} {'' if by_budget else outcome}")
    if rates:
        print(f"per evaluation: {1e6 * min(rates):.2f} to {1e6 * max(rates):.2f} us")
    return 0


if __name__ == "__main__":
    sys.exit(main())
