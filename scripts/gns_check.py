"""Train geoelements/gns's own simulator on a `harness export --format gns` folder, unmodified,
for a few steps, then run its rollout on the test split: the check that our npz layout is a
dataset that GNS trains on, not only one its loader opens (issue 16).

Run by `make check-gns` in the venv it builds (.venv-gns), with GNS's source tree (the folder
holding its `gns` package). Runs its `gns/train.py` as its README does, in two processes (train,
then rollout), echoes their output and ends with one JSON line: the losses, the kinematic
counts its mask gives, the rollout loss, seconds and peak memory. Exits non-zero when a loss
is not finite, when no step was logged, when no rollout was written, or when its kinematic
mask (type 3) does not hold exactly the export's obstacle particles (by the codes in its
metadata.json).
"""

import argparse
import json
import math
import os
import re
import resource
import subprocess
import sys
import time

import numpy as np

from check_report import Watchdog, finish, loss_summary

# geoelements/gns's train.py: particles of this type follow their recorded positions.
KINEMATIC_PARTICLE_ID = 3


def run(gns_dir, flags, watchdog):
    """One `python gns/train.py` run from GNS's own tree, its memory watched; its printed
    lines, echoed."""
    command = [sys.executable, os.path.join(gns_dir, "gns", "train.py"), *flags]
    print("+", " ".join(command), flush=True)
    lines = []
    with subprocess.Popen(command, cwd=gns_dir, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True) as child:
        watchdog.watch_child(child.pid)
        for line in child.stdout:
            sys.stdout.write(line)
            lines.append(line.rstrip("\n"))
    if child.returncode != 0:
        raise SystemExit(f"gns check: {command[1]} {flags[0]} exited with {child.returncode}")
    return lines


def kinematic_counts(dataset):
    """How GNS's rule (type == 3 is kinematic) splits the first training trajectory, and the
    codes it holds."""
    with np.load(os.path.join(dataset, "train.npz"), allow_pickle=True) as data:
        _, particle_type = next(iter(data.values()))
    particle_type = np.asarray(particle_type)
    kinematic = particle_type == KINEMATIC_PARTICLE_ID
    return {
        "particles": int(kinematic.size),
        "kinematic": int(kinematic.sum()),
        "free": int((~kinematic).sum()),
        "codes": sorted(int(c) for c in np.unique(particle_type)),
    }


def floats(pattern, lines):
    found = (re.search(pattern, line) for line in lines)
    return [float(m.group(1)) for m in found if m]


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("gns_dir", help="geoelements/gns's source tree (holds gns/train.py)")
    p.add_argument("dataset", help="a `harness export --format gns` folder (metadata.json, *.npz)")
    p.add_argument("--out", required=True, help="where GNS's checkpoints and rollouts go")
    p.add_argument("--steps", type=int, default=20)
    args = p.parse_args()

    data = os.path.abspath(args.dataset) + "/"  # train.py joins paths by concatenation
    models = os.path.abspath(os.path.join(args.out, "models")) + "/"
    rollouts = os.path.abspath(os.path.join(args.out, "rollouts")) + "/"
    counts = kinematic_counts(args.dataset)
    with open(os.path.join(args.dataset, "metadata.json")) as f:
        codes = json.load(f)["particle_types"]

    watchdog = Watchdog("gns", f"GNS trained and rolled out on {args.dataset}")
    start = time.monotonic()
    train = run(
        args.gns_dir,
        [
            "--mode=train",
            f"--data_path={data}",
            f"--model_path={models}",
            f"--ntraining_steps={args.steps}",
            "--batch_size=1",
            f"--validation_interval={max(args.steps // 2, 1)}",
            f"--nsave_steps={args.steps}",
        ],
        watchdog,
    )
    trained = time.monotonic() - start
    rollout = run(
        args.gns_dir,
        [
            "--mode=rollout",
            f"--data_path={data}",
            f"--model_path={models}",
            f"--model_file=model-{args.steps}.pt",
            f"--output_path={rollouts}",
        ],
        watchdog,
    )
    seconds = time.monotonic() - start

    losses = floats(r"step = \d+/\d+, loss = (\S+)$", train)
    valid = floats(r"Validation loss at \d+: (\S+)$", train)
    rollout_losses = floats(r"Mean loss on rollout prediction: (\S+)$", rollout)
    written = sorted(f for f in os.listdir(rollouts) if f.endswith(".pkl")) if os.path.isdir(rollouts) else []
    children = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 2**20
    summary = {
        **loss_summary(losses),
        "validation_losses": valid,
        "particles": counts,
        "export_codes": codes,
        "rollout_mean_position_mse": rollout_losses[-1] if rollout_losses else None,
        "rollouts_written": len(written),
        "train_seconds": round(trained, 1),
        "seconds": round(seconds, 1),
        "peak_rss_gib": round(children, 2),
    }
    print(json.dumps(summary))

    problems = []
    if not losses:
        problems.append("no training step was logged")
    if any(not math.isfinite(x) for x in losses + valid + rollout_losses):
        problems.append("a loss is not finite")
    if not written:
        problems.append("its rollout wrote no trajectory")
    materials = {codes[m] for m in ("water", "sand", "snow")}
    if KINEMATIC_PARTICLE_ID in materials or codes["obstacle"] != KINEMATIC_PARTICLE_ID:
        problems.append(f"the export's codes {codes} do not make exactly its obstacles kinematic")
    if not set(counts["codes"]) <= materials | {codes["obstacle"]} or max(counts["codes"]) >= 9:
        problems.append(f"codes {counts['codes']} are not the export's or exceed GNS's 9 types")
    if counts["kinematic"] == 0:
        problems.append("no obstacle particle: GNS would never see the obstacles")
    if counts["free"] == 0:
        problems.append("no particle is free: GNS would learn nothing")
    return finish("gns", problems)


if __name__ == "__main__":
    sys.exit(main())
