"""Train LagrangeBench 0.2.0's own GNS on a `harness export` folder, unmodified, for a few
steps, then run its inference on the validation split: the check that our export is a
dataset LagrangeBench trains on, not only one its loader opens (issue 16).

Run by `make check-lagrangebench` in the venv it builds (.venv-lb). Prints LagrangeBench's own
log and ends with one JSON line: the losses, the kinematic counts its mask gives, the
validation metrics, seconds and peak memory. Exits non-zero when a loss is not finite, when
the simulated particles count as kinematic or the obstacle particles do not, or when no step
was logged. Refuses before LagrangeBench starts when the neighbour lists the export estimates
(its metadata's `neighbour_list`) do not fit in the memory available, and stops it with a
message (status 75) if it grows past that anyway.
"""

import argparse
import contextlib
import io
import json
import math
import os
import re
import resource
import sys
import time

# LagrangeBench reads these before jax is imported (its main.py sets them the same way).
os.environ.setdefault("JAX_PLATFORMS", "cpu")
os.environ.setdefault("XLA_PYTHON_CLIENT_MEM_FRACTION", "0.75")

import numpy as np  # noqa: E402
from omegaconf import OmegaConf  # noqa: E402

from check_report import (  # noqa: E402
    CEILING_SHARE,
    GIB,
    OVER_MEMORY,
    Watchdog,
    available_bytes,
    finish,
    loss_summary,
)


class Tee(io.TextIOBase):
    """Echo LagrangeBench's prints and keep them, to read its losses back."""

    def __init__(self, stream):
        self.stream = stream
        self.lines = []
        self.partial = ""

    def write(self, text):
        self.stream.write(text)
        self.stream.flush()
        self.partial += text
        *done, self.partial = self.partial.split("\n")
        self.lines.extend(done)
        return len(text)


def config(args):
    """LagrangeBench's defaults with its GNS, our folder, and a budget of a few steps."""
    from lagrangebench.defaults import defaults

    ours = {
        "mode": "all",
        "seed": 0,
        "dtype": "float32",
        "dataset": {"src": os.path.abspath(args.dataset), "name": "hgbench"},
        "model": {"name": "gns"},
        "train": {"step_max": args.steps, "num_workers": 0},
        "eval": {
            "n_rollout_steps": args.rollout_steps,
            "train": {"n_trajs": args.valid_trajs},
            "infer": {
                "n_trajs": args.valid_trajs,
                "metrics": ["mse", "e_kin"],
                "out_type": "none",
                "batch_size": 1,
            },
            "rollout_dir": os.path.join(args.out, "rollout"),
        },
        "logging": {
            "log_steps": 1,
            "eval_steps": args.steps,
            "ckp_dir": os.path.join(args.out, "ckp"),
            "run_name": "check",
        },
    }
    return OmegaConf.merge(defaults, OmegaConf.create(ours))


def kinematic_counts(dataset):
    """How LagrangeBench's own mask splits the first training trajectory's particles."""
    from lagrangebench.data import H5Dataset
    from lagrangebench.utils import get_kinematic_mask

    train = H5Dataset("train", dataset_path=os.path.abspath(dataset), name="hgbench")
    _, particle_type = train[0]
    kinematic = np.asarray(get_kinematic_mask(particle_type))
    return {
        "particles": int(particle_type.size),
        "kinematic": int(kinematic.sum()),
        "free": int((~kinematic).sum()),
    }


def neighbour_lists_fit(metadata):
    """None when the export's estimate of LagrangeBench's neighbour lists fits in the memory
    available (or it has none), else why not."""
    estimate = metadata.get("neighbour_list")
    if estimate is None:
        return None
    available = available_bytes()
    if estimate["peak_bytes"] <= CEILING_SHARE * available:
        return None
    return (
        f"LagrangeBench's neighbour lists would take {estimate['peak_bytes'] / GIB:.1f} GiB "
        f"({estimate['first_frame_bytes'] / GIB:.1f} built for the first frames, "
        f"{estimate['worst_bytes'] / GIB:.1f} for the densest: {estimate['particles']} particles, "
        f"{estimate['mean_neighbours']:.1f} neighbours each at radius {estimate['radius']}, "
        f"{estimate['cells']} cells holding up to {estimate['worst_occupancy']}), and "
        f"{available / GIB:.1f} GiB is available: its cell list takes memory in the cells of the box "
        "times the square of the densest cell's count, so export a coarser grid "
        "(solver.grid_resolution) or run it on a larger machine"
    )


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("dataset", help="a `harness export` folder (metadata.json, train.h5, ...)")
    p.add_argument("--out", required=True, help="where LagrangeBench's checkpoints go")
    p.add_argument("--steps", type=int, default=20)
    p.add_argument("--rollout-steps", type=int, default=10)
    p.add_argument("--valid-trajs", type=int, default=2)
    args = p.parse_args()

    with open(os.path.join(args.dataset, "metadata.json")) as f:
        metadata = json.load(f)
    refusal = neighbour_lists_fit(metadata)
    if refusal:
        print(f"lagrangebench check: {refusal}", file=sys.stderr)
        return OVER_MEMORY
    counts = kinematic_counts(args.dataset)
    walls = int(metadata.get("obstacle_particles", 0))
    Watchdog("lagrangebench", f"LagrangeBench trained and evaluated on {args.dataset}")

    from lagrangebench.runner import train_or_infer

    tee = Tee(sys.stdout)
    start = time.monotonic()
    with contextlib.redirect_stdout(tee):
        train_or_infer(config(args))
    seconds = time.monotonic() - start

    losses = [float(m.group(1)) for m in map(re.compile(r"train/loss: (\S+)\.$").search, tee.lines) if m]
    metrics = [line for line in tee.lines if line.startswith("{") and "val/" in line]
    summary = {
        **loss_summary(losses),
        "particles": counts,
        "obstacle_particles": walls,
        "valid_metrics": metrics[-1] if metrics else None,
        "seconds": round(seconds, 1),
        "peak_rss_gib": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20, 2),
        "estimated_neighbour_lists_gib": (
            round(metadata["neighbour_list"]["peak_bytes"] / GIB, 2) if "neighbour_list" in metadata else None
        ),
    }
    print(json.dumps(summary))

    problems = []
    if not losses:
        problems.append("no training step was logged")
    if any(not math.isfinite(x) for x in losses):
        problems.append("a training loss is not finite")
    if counts["kinematic"] != walls:
        problems.append(
            f"{counts['kinematic']} particles count as kinematic, but the export has {walls} "
            "obstacle particles: a material code reads as a wall"
        )
    if counts["free"] == 0:
        problems.append("no particle is free: LagrangeBench would learn nothing")
    return finish("lagrangebench", problems)


if __name__ == "__main__":
    sys.exit(main())
