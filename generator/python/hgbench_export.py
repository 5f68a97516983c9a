"""Writes the GNS layout (geoelements/gns's data_loader): one .npz per split whose every entry is
a trajectory, an object array (positions [frames, particles, dim], particle_type [particles]).
Object arrays are pickles, so NumPy writes them; the Rust side hands over plain arrays."""

import numpy as np


def save_gns_npz(path, trajectories):
    """`trajectories`: a list of (positions float32 [F, N, 3], particle_type int64 [N])."""
    items = {}
    for i, (positions, types) in enumerate(trajectories):
        # Built element by element: np.array((a, b), dtype=object) would try to broadcast them.
        item = np.empty(2, dtype=object)
        item[0] = positions
        item[1] = types
        items[f"trajectory{i}"] = item
    # A file object, so NumPy does not append ".npz" to the temporary name.
    with open(path, "wb") as f:
        np.savez_compressed(f, **items)
