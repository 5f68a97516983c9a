"""Run one scene in Taichi Elements (taichi-dev/taichi_elements, its engine/mpm_solver.py,
unmodified), the paper's data source: the scene as `harness bench taichi-elements` writes it
(particles, material, planes, grid, frames), every frame's positions written back for the
harness to measure as it measures its own solver's.

Run by the harness in the project venv (Taichi 1.7.4), one scene a process (Taichi
initialises once a process). Writes OUT.bin (float32, frames x particles x 3, frame 0 the
initial state) and OUT.json (frames, particles, wall seconds, substeps a frame).
"""

import argparse
import contextlib
import io
import json
import math
import sys
import time

import numpy as np


def solver(te_dir, scene):
    """Taichi Elements' MPMSolver at the scene's grid, its sand's friction angle set as the
    scene asks (Taichi Elements fixes 45 degrees in its constructor; `alpha` is the
    Drucker-Prager coefficient it derives from it)."""
    sys.path.insert(0, te_dir)
    import taichi as ti

    ti.init(arch=ti.cpu, cpu_max_num_threads=1, log_level=ti.WARN, offline_cache=False)
    from engine.mpm_solver import MPMSolver

    n = scene["grid_resolution"]
    mpm = MPMSolver(res=(n, n, n), size=1, max_num_particles=2**20, use_voxelizer=False)
    if scene.get("friction_angle_deg") is not None:
        sin_phi = math.sin(math.radians(scene["friction_angle_deg"]))
        mpm.alpha = math.sqrt(2 / 3) * 2 * sin_phi / (3 - sin_phi)
    mpm.set_gravity((0, -scene["gravity"], 0))
    # Walls that material may leave, with Coulomb friction, as this project's solver has them.
    for plane in scene["planes"]:
        mpm.add_surface_collider(
            plane["point"], plane["normal"], surface=MPMSolver.surface_separate, friction=plane["friction"]
        )
    materials = {
        "water": MPMSolver.material_water,
        "sand": MPMSolver.material_sand,
        "snow": MPMSolver.material_snow,
    }
    particles = np.asarray(scene["particles"], dtype=np.float32)
    mpm.add_particles(particles=particles, material=materials[scene["material"]])
    return mpm


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("te_dir", help="taichi_elements's source tree (holds engine/mpm_solver.py)")
    p.add_argument("scene", help="the scene (JSON) `harness bench taichi-elements` wrote")
    p.add_argument("--out", required=True, help="OUT.bin and OUT.json are written")
    args = p.parse_args()
    with open(args.scene) as f:
        scene = json.load(f)

    mpm = solver(args.te_dir, scene)
    frames = [mpm.particle_info()["position"]]
    start = time.monotonic()
    # Its step prints a dot a substep; the harness reads only the files.
    with contextlib.redirect_stdout(io.StringIO()):
        for _ in range(scene["frames"] - 1):
            mpm.step(scene["frame_dt"])
            frames.append(mpm.particle_info()["position"])
    seconds = time.monotonic() - start
    np.stack(frames).astype("<f4").tofile(args.out + ".bin")
    with open(args.out + ".json", "w") as f:
        json.dump(
            {
                "frames": len(frames),
                "particles": int(frames[0].shape[0]),
                "seconds": seconds,
                "substeps_per_frame": int(scene["frame_dt"] / mpm.default_dt) + 1,
            },
            f,
        )


if __name__ == "__main__":
    main()
