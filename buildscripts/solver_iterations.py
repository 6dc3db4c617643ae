"""Newton iterations per fiber and pose of the quasistatic solver along the
default specimen's trajectories, at one resolution and axial law: the
figures of docs/speed-accuracy.md and fmu_src/core/newton.c on the slack-fiber
shift.  The poses are those of tests/python/test_slack_fibers.py (every pose,
or `--poses N` evenly spaced, the first and last among them).

    .venv/bin/python buildscripts/solver_iterations.py dist/ACLFiber_fmi2.fmu \\
        --particles 320 --poses 17 --law blankevoort --max-iterations 2000

Iterations are the FMU output solver.iterations summed over initialization
and every doStep (pose bisections included), over fibers x poses reached.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "python"))

LAWS = {"linear": 1, "blankevoort": 2}  # axialLaw
TRAJECTORIES = ("passive_flexion", "anterior_laxity", "anterior_laxity_acld")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("fmu", help="an ACLFiber FMU (.fmu or extracted folder)")
    ap.add_argument("--specimen", default=str(REPO / "data/specimens/human_lenhart2015"))
    ap.add_argument("--particles", type=int, default=20, help="particlesPerFiber")
    ap.add_argument("--poses", type=int, default=0, help="evenly spaced poses (0: all)")
    ap.add_argument("--law", choices=LAWS, default="blankevoort")
    ap.add_argument("--max-iterations", type=int, default=100, help="maxIterations")
    ap.add_argument("--trajectory", action="append", choices=TRAJECTORIES)
    ap.add_argument(
        "--param", action="append", default=[], metavar="NAME=VALUE", help="another parameter"
    )
    args = ap.parse_args(argv)
    from aclfiber import fmu as fmu_mod, stepping
    from aclfiber.prom import run_parameters
    from aclfiber.specimen import load_specimen
    from aclfiber.trajectory import load_trajectory

    spec = load_specimen(args.specimen)
    base = run_parameters(fmu_mod.read_description(args.fmu), spec, args.specimen)
    params = {
        **base,
        "axialLaw": LAWS[args.law],
        "particlesPerFiber": args.particles,
        "maxIterations": args.max_iterations,
        **{k: float(v) for k, v in (p.split("=", 1) for p in args.param)},
    }
    for name in args.trajectory or TRAJECTORIES:
        poses = load_trajectory(spec, name).pose_vectors()
        if args.poses:
            poses = poses[np.unique(np.linspace(0, len(poses) - 1, args.poses).round().astype(int))]
        t0 = time.process_time()
        with fmu_mod.FMU(args.fmu) as f:
            run = stepping.run(
                f,
                poses,
                stepping.Schedule.fixed(len(poses), 0.01),
                params,
                read=lambda f: f.read_integers(["solver.iterations"])[0],
            )
            fibers = fmu_mod.fiber_count(f.md)
        reached = max(len(run.values), 1)
        print(
            f"{name}: {args.law}, {args.particles} particles, {len(poses)} poses: "
            f"{sum(run.values) / (fibers * reached):.2f} iterations per fiber and pose, "
            f"{time.process_time() - t0:.1f} s CPU"
            + (f"; REFUSED: {run.error}" if run.error else ""),
            flush=True,
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
