"""MLS-MPM for water, sand and snow with convex obstacles: the solver behind `harness dataset`.

Written for hgbench from the published equations:
  - MLS-MPM transfer and force discretisation: Hu et al. 2018, "A moving least squares material
    point method with displacement discontinuity and two-way rigid body coupling" (quadratic
    B-splines, APIC affine momentum of Jiang et al. 2015).
  - water: weakly compressible, Kirchhoff pressure tau = K J (J - 1) I on the tracked volume
    ratio J (fixed-corotated model with mu = 0); pairs closer than half a particle spacing are
    pushed apart once a frame against tensile clumping (`separate_water`).
  - snow: fixed-corotated elasticity with the plasticity clamp and hardening of Stomakhin et al.
    2013, "A material point method for snow simulation".
  - sand: Hencky elasticity with the Drucker-Prager return mapping of Klar et al. 2016,
    "Drucker-Prager elastoplasticity for sand animation".

Boundaries (floor, walls and obstacles) are Coulomb-frictional with a coefficient per material,
applied twice: on a band of grid nodes at the surface (momentum, friction; see OBSTACLE_BAND),
and on the particles after G2P, which are moved back onto the surface along the signed
distance's gradient (positions: the grid condition alone let them rest up to a node layer
inside). Each substep's size is re-checked against the CFL bound from the speeds of the substep
before it.

The Rust driver (generator/src/driver.rs) owns everything else: it samples the scene, describes
obstacles as intersections of half-spaces, spheres and cones (the `constraints`), picks the
capacity, and copies positions out once a frame.

Design constraints (docs/solver.md): field shapes are fixed at construction (capacity, grid), the
particle count is a runtime argument, so one compiled kernel serves every scene; each frame is one
kernel launch whose loops all run serially on one thread, which is bit-reproducible and, on small
scenes, faster than Taichi's parallel loops (one worker process per core gives the parallelism).
"""

import math
import os

os.environ["ENABLE_TAICHI_HEADER_PRINT"] = "0"  # before the import, which prints the banner
import taichi as ti  # noqa: E402

from hgbench_svd import svd3_pair  # noqa: E402

# The Rust side names these too (dataset::Material, generator::shapes::Constraint::CODES) and
# checks at import that they agree.
WATER, SAND, SNOW = 0, 1, 2
PLANE, SPHERE, CONE = 0, 1, 2
# Grid nodes outside the unit cube on each side; the walls sit exactly on the domain faces
# (node PAD is at 0, node PAD + res at 1).
PAD = 3
# Cap on the SVD's Jacobi sweeps; it stops at f32 resolution, after two or three for an MPM F.
SVD_MAX_SWEEPS = 6
# The boundary condition's band of grid nodes, in cells: every node closer than OBSTACLE_BAND
# outside a surface (and all inside it), one rule for obstacles and the domain's walls (whose
# faces lie on a node layer, so their band is that layer and the ones beyond). A band at the
# surface itself leaves the particles next to it on nodes without friction (a 30-degree sand
# slid off a 15-degree incline); a wall band one layer deeper than the obstacles' (as this solver
# had) holds the two particle layers on the floor by their nodes instead of by a pressure
# (hydrostatics failed there) and rests material a cell higher on the domain's floor than on an
# obstacle's: docs/solver-references.md, "The floor band".
OBSTACLE_BAND = 0.5
# Water pairs closer than this many particle spacings (dx / 2) are pushed apart at the end of
# each frame, each particle by half the overlap (see `separate_water`).
WATER_SEPARATION = 0.5

_initialised = False


def shutdown():
    """Finalises Taichi, which writes its offline kernel cache. A plain Python does this at
    exit; the Rust side embeds an interpreter that never exits and calls this instead."""
    global _initialised
    if _initialised:
        ti.reset()
        _initialised = False


def init_taichi(cache_dir):
    """ti.init once per process, with its banner and log lines kept off our stdout."""
    global _initialised
    if _initialised:
        return
    os.environ["ENABLE_TAICHI_HEADER_PRINT"] = "0"
    saved = os.dup(1)
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1)
    try:
        ti.init(
            arch=ti.cpu,
            cpu_max_num_threads=1,
            default_fp=ti.f32,
            default_ip=ti.i32,
            offline_cache=True,
            offline_cache_file_path=cache_dir,
            log_level=ti.ERROR,
            random_seed=0,
        )
    finally:
        os.dup2(saved, 1)
        os.close(saved)
        os.close(devnull)
    _initialised = True


@ti.data_oriented
class Solver:
    """One scene at a time; `capacity` particles and `max_constraints` obstacle constraints."""

    def __init__(self, capacity, res, materials, max_constraints=128, max_obstacles=32):
        self.capacity = capacity
        self.res = res
        self.dx = 1.0 / res
        self.inv_dx = float(res)
        self.p_vol = (self.dx * 0.5) ** 3  # 8 particles per cell
        nodes = res + 2 * PAD + 1
        self.nodes = nodes

        self.x = ti.Vector.field(3, ti.f32, capacity)
        self.v = ti.Vector.field(3, ti.f32, capacity)
        self.C = ti.Matrix.field(3, 3, ti.f32, capacity)
        self.F = ti.Matrix.field(3, 3, ti.f32, capacity)
        self.stress = ti.Matrix.field(3, 3, ti.f32, capacity)  # Kirchhoff, of this substep
        # water: volume ratio J; snow: plastic volume J_p; sand: unused (1).
        self.Jp = ti.field(ti.f32, capacity)
        self.material = ti.field(ti.i32, capacity)

        # Per node (momentum, then velocity; mass; mass times the boundary friction coefficient,
        # which makes a mixed node's coefficient the mass-weighted mean) side by side.
        self.grid = ti.Vector.field(5, ti.f32, (nodes, nodes, nodes))

        # Per material (indexed by WATER, SAND, SNOW).
        self.rho = ti.field(ti.f32, 3)
        self.mu0 = ti.field(ti.f32, 3)
        self.la0 = ti.field(ti.f32, 3)
        self.wave_speed0 = ti.field(ti.f32, 3)
        self.snow_theta = ti.Vector.field(3, ti.f32, ())  # critical compression, stretch, hardening
        self.sand_alpha = ti.field(ti.f32, ())
        self.gravity = ti.field(ti.f32, ())
        self.friction = ti.field(ti.f32, 3)  # Coulomb coefficient on every boundary
        self.set_materials(materials)

        # Obstacles: obstacle o is the intersection of constraints [start[o], start[o] + count[o]).
        self.n_obstacles = ti.field(ti.i32, ())
        self.obs_start = ti.field(ti.i32, max_obstacles)
        self.obs_count = ti.field(ti.i32, max_obstacles)
        # Bounding sphere (centre, radius) per obstacle: nodes outside it skip its constraints.
        self.obs_bound = ti.Vector.field(4, ti.f32, max_obstacles)
        self.c_type = ti.field(ti.i32, max_constraints)
        self.c_a = ti.Vector.field(3, ti.f32, max_constraints)
        self.c_b = ti.Vector.field(3, ti.f32, max_constraints)
        self.c_s = ti.Vector.field(2, ti.f32, max_constraints)
        self.max_constraints = max_constraints
        self.max_obstacles = max_obstacles

        # max |v| and max material wave speed after the last substep, for the next CFL bound.
        self.speed = ti.Vector.field(2, ti.f32, ())
        # Substeps the last frame took; minus the count it asked for when that passed the limit.
        self.frame_substeps = ti.field(ti.i32, ())
        # Particles whose velocity left the finite floats in the frame's last substep: a max over
        # speeds drops a NaN, so the blow-up is counted, not read from the largest speed.
        self.nonfinite = ti.field(ti.i32, ())
        # The nodes the last substep gave mass, in the order it did: only they are updated and
        # cleared (a scene's groups are far apart, so their bounding box is mostly empty grid).
        self.touched = ti.Vector.field(3, ti.i32, nodes**3)
        self.n_touched = ti.field(ti.i32, ())
        # Water particles binned by cells of one particle spacing (a linked list per cell, -1
        # ends it), for `separate_water`; one empty cell of margin on each side.
        self.sep_cells = 2 * res + 3
        self.sep_head = ti.field(ti.i32, (self.sep_cells,) * 3)
        self.sep_next = ti.field(ti.i32, capacity)
        self.sep_shift = ti.Vector.field(3, ti.f32, capacity)
        self.sep_head.fill(-1)
        self.n = 0

    def set_materials(self, m):
        for code, name in ((WATER, "water"), (SAND, "sand"), (SNOW, "snow")):
            p = m[name]
            e, nu = p["youngs_modulus"], p["poisson_ratio"]
            mu = e / (2 * (1 + nu))
            la = e * nu / ((1 + nu) * (1 - 2 * nu))
            if code == WATER:
                # Weakly compressible: no shear, bulk modulus K as the pressure stiffness.
                la, mu = e / (3 * (1 - 2 * nu)), 0.0
            self.rho[code] = p["density"]
            self.mu0[code] = mu
            self.la0[code] = la
            self.wave_speed0[code] = math.sqrt((la + 2 * mu) / p["density"])
            self.friction[code] = p["boundary_friction"]
        s = m["snow"]
        self.snow_theta[None] = [s["critical_compression"], s["critical_stretch"], s["hardening"]]
        sin_phi = math.sin(math.radians(m["sand"]["friction_angle_deg"]))
        self.sand_alpha[None] = math.sqrt(2.0 / 3.0) * 2 * sin_phi / (3 - sin_phi)
        self.gravity[None] = m["gravity"]

    # ---------------------------------------------------------------- scene set-up

    def load(self, x, v, material, obs_start, obs_count, obs_bound, c_type, c_a, c_b, c_s):
        n = x.shape[0]
        if n > self.capacity:
            raise ValueError(f"scene has {n} particles, this solver was built for {self.capacity}")
        if c_type.shape[0] > self.max_constraints or obs_start.shape[0] > self.max_obstacles:
            raise ValueError("too many obstacles or obstacle constraints for this solver")
        self.n = n
        self._load_particles(n, x, v, material)
        self.n_obstacles[None] = obs_start.shape[0]
        self._load_obstacles(
            obs_start.shape[0], c_type.shape[0], obs_start, obs_count, obs_bound, c_type, c_a, c_b, c_s
        )
        self._update_speed(n)

    @ti.kernel
    def _load_particles(self, n: ti.i32, x: ti.types.ndarray(), v: ti.types.ndarray(), m: ti.types.ndarray()):
        for p in range(n):
            self.x[p] = [x[p, 0], x[p, 1], x[p, 2]]
            self.v[p] = [v[p, 0], v[p, 1], v[p, 2]]
            self.C[p] = ti.Matrix.zero(ti.f32, 3, 3)
            self.F[p] = ti.Matrix.identity(ti.f32, 3)
            self.Jp[p] = 1.0
            self.material[p] = m[p]

    @ti.kernel
    def _load_obstacles(
        self,
        k: ti.i32,
        nc: ti.i32,
        start: ti.types.ndarray(),
        count: ti.types.ndarray(),
        bound: ti.types.ndarray(),
        t: ti.types.ndarray(),
        a: ti.types.ndarray(),
        b: ti.types.ndarray(),
        s: ti.types.ndarray(),
    ):
        for o in range(k):
            self.obs_start[o] = start[o]
            self.obs_count[o] = count[o]
            self.obs_bound[o] = [bound[o, 0], bound[o, 1], bound[o, 2], bound[o, 3]]
        for c in range(nc):
            self.c_type[c] = t[c]
            self.c_a[c] = [a[c, 0], a[c, 1], a[c, 2]]
            self.c_b[c] = [b[c, 0], b[c, 1], b[c, 2]]
            self.c_s[c] = [s[c, 0], s[c, 1]]

    # ---------------------------------------------------------------- per frame

    def step_frame(self, frame_dt, cfl, max_substeps):
        """Advances one frame; returns the number of substeps. Each substep's size is checked
        against cfl dx / (max |v| + max wave speed) at the substep's start."""
        self._advance(self.n, frame_dt, cfl, max_substeps)
        substeps = self.frame_substeps[None]
        vmax, cmax = self.speed[None][0], self.speed[None][1]
        bad = self.nonfinite[None]
        if bad > 0 or not (math.isfinite(vmax) and math.isfinite(cmax)):
            raise FloatingPointError(
                f"{bad} particle velocities are not finite (largest finite speed {vmax:.3g} m/s): "
                "the simulation blew up"
            )
        if substeps < 0:
            raise FloatingPointError(
                f"CFL bound asks for {-substeps} substeps (max speed {vmax:.3g} m/s), over the limit {max_substeps}"
            )
        return substeps

    def positions(self, out):
        """Copies the current positions into `out`, a float32 array of shape (n, 3)."""
        self._export(self.n, out)
        return out

    @ti.kernel
    def _export(self, n: ti.i32, out: ti.types.ndarray()):
        for p in range(n):
            for d in ti.static(range(3)):
                out[p, d] = self.x[p][d]

    def volume_ratios(self, out):
        """Copies each particle's tracked volume ratio into `out`, float32 of shape (n,): J for
        water (its pressure is K (1 - J)), the plastic J for snow, 1 for sand."""
        self._export_volume(self.n, out)
        return out

    @ti.kernel
    def _export_volume(self, n: ti.i32, out: ti.types.ndarray()):
        for p in range(n):
            out[p] = self.Jp[p]

    @ti.kernel
    def grid_mass(self) -> ti.f64:
        """Mass on the grid after the last substep's particle-to-grid transfer."""
        total = ti.cast(0.0, ti.f64)
        ti.loop_config(serialize=True)
        for t in range(self.n_touched[None]):
            total += ti.cast(self.grid[self.touched[t]][3], ti.f64)
        return total

    @ti.kernel
    def particle_mass(self, n: ti.i32) -> ti.f64:
        total = ti.cast(0.0, ti.f64)
        ti.loop_config(serialize=True)
        for p in range(n):
            total += ti.cast(self.p_vol * self.rho[self.material[p]], ti.f64)
        return total

    @ti.func
    def wave_speed(self, p):
        m = self.material[p]
        c = self.wave_speed0[m]
        if m == SNOW:
            c *= ti.sqrt(self.hardening(self.Jp[p]))
        return c

    @ti.func
    def hardening(self, jp):
        return ti.min(ti.max(ti.exp(self.snow_theta[None][2] * (1.0 - jp)), 0.1), 5.0)

    @ti.kernel
    def _update_speed(self, n: ti.i32):
        if n >= 0:  # serial, like _advance
            self.measure_speeds(n)

    @ti.func
    def measure_speeds(self, n):
        """Max particle speed and max material wave speed, for the first substep's CFL bound."""
        vmax, cmax = 0.0, 0.0
        for p in range(n):
            vmax = ti.max(vmax, self.v[p].norm())
            cmax = ti.max(cmax, self.wave_speed(p))
        self.speed[None] = [vmax, cmax]

    @ti.func
    def obstacle_sdf(self, pos):
        """Signed distance to the nearest obstacle and the outward normal of its nearest face.
        Each obstacle is an intersection of convex constraints, so its distance is the max of the
        constraints' (exact inside, a lower bound outside: the boundary condition needs inside)."""
        best = 1e9
        best_n = ti.Vector([0.0, 0.0, 0.0])
        for o in range(self.n_obstacles[None]):
            b = self.obs_bound[o]
            if (pos - ti.Vector([b[0], b[1], b[2]])).norm() > b[3] + self.dx:
                continue  # a cell outside the bounding sphere: neither inside nor in the band
            phi = -1e9
            nrm = ti.Vector([0.0, 0.0, 0.0])
            for c in range(self.obs_start[o], self.obs_start[o] + self.obs_count[o]):
                t = self.c_type[c]
                d = 0.0
                g = ti.Vector([0.0, 0.0, 0.0])
                if t == PLANE:
                    g = self.c_a[c]
                    d = g.dot(pos) - self.c_s[c][0]
                elif t == SPHERE:
                    r = pos - self.c_a[c]
                    length = r.norm()
                    d = length - self.c_s[c][0]
                    g = r / ti.max(length, 1e-9)
                else:  # CONE: apex c_a, unit axis c_b into the cone, (cos, sin) of the half-angle
                    q = pos - self.c_a[c]
                    h = q.dot(self.c_b[c])
                    radial = q - h * self.c_b[c]
                    r = radial.norm()
                    rhat = radial / ti.max(r, 1e-9)
                    d = r * self.c_s[c][0] - h * self.c_s[c][1]
                    g = self.c_s[c][0] * rhat - self.c_s[c][1] * self.c_b[c]
                if d > phi:
                    phi = d
                    nrm = g
            if phi < best:
                best = phi
                best_n = nrm
        return best, best_n

    @ti.kernel
    def _advance(self, n: ti.i32, frame_dt: ti.f32, cfl: ti.f32, max_substeps: ti.i32):
        # Inside an `if`, no loop is at the kernel's outermost scope: the whole frame becomes one
        # serial task (atomics demoted to plain adds), so the touched-node list needs no locks.
        if n >= 0:
            # Equal substeps while the bound holds (the frame splits as ceil(frame_dt / bound));
            # when a substep's bound falls below the current size (an impact, snow hardening),
            # what is left of the frame is split again at the new bound.
            remaining, dt, left, count, started = frame_dt, 0.0, 0, 0, False
            while left > 0 or not started:
                started = True
                speed = self.speed[None]
                bound = cfl * self.dx / ti.max(speed[0] + speed[1], 1e-6)
                if left == 0 or dt > bound:
                    # In floats first: a tiny bound must not overflow the integer count.
                    wanted = ti.max(1.0, ti.ceil(remaining / bound))
                    if not (wanted <= ti.cast(max_substeps - count, ti.f32)):
                        count = -(count + ti.cast(ti.min(wanted, 1e9), ti.i32))
                        left = -1
                    else:
                        left = ti.cast(wanted, ti.i32)
                        dt = remaining / left
                if left > 0:
                    self.substep(n, dt)
                    remaining = ti.max(remaining - dt, 0.0)
                    left -= 1
                    count += 1
            if count > 0:
                self.separate_water(n)
            self.frame_substeps[None] = count

    @ti.func
    def substep(self, n, dt):
        # Every other node is still zero: only touched nodes are ever written.
        for t in range(self.n_touched[None]):
            self.grid[self.touched[t]] = [0.0, 0.0, 0.0, 0.0, 0.0]
        self.n_touched[None] = 0
        cmax = self.constitutive_update(n, dt)
        self.p2g(n, dt)
        # Each node's update reads only that node, so the order does not matter.
        for t in range(self.n_touched[None]):
            self.grid_update(self.touched[t], dt)
        v2max, bad = 0.0, 0
        for p in range(n):
            v2 = self.g2p(p, dt)
            if not (v2 <= 1e30):  # true for NaN and inf
                bad += 1
            v2max = ti.max(v2max, v2)
        self.speed[None] = [ti.sqrt(v2max), cmax]
        self.nonfinite[None] = bad

    @ti.func
    def sep_cell(self, xp):
        c = ti.cast(xp * (2.0 * self.inv_dx), ti.i32) + 1
        return ti.max(ti.min(c, self.sep_cells - 2), 1)

    @ti.func
    def separate_water(self, n):
        """Pushes apart water particles closer than WATER_SEPARATION spacings, each by half the
        overlap (pairwise and symmetric, so the centroid stays), then back out of any boundary.
        Against tensile clumping: the grid cannot see how particles sit within a cell, and in
        tension they pair up (a 2 s dam break left 9.7% of 20k particles with a neighbour within
        a quarter spacing; with this, none). Positions only: G2P sets the velocities from the
        grid each substep. Once a frame, at its end: after every substep it cost 1.6-1.8x a
        substep of an all-water scene, after every 4th 1.2-1.3x, once a frame 1.0-1.1x, and all
        three left no clumps and the same accelerations in the resting pool (median 0.39 m/s^2,
        0.36 without), on a 20k-particle dam break (the commit that added it has the figures)."""
        r0 = WATER_SEPARATION * 0.5 * self.dx
        for p in range(n):
            if self.material[p] == WATER:
                c = self.sep_cell(self.x[p])
                self.sep_next[p] = self.sep_head[c]
                self.sep_head[c] = p
        for p in range(n):
            shift = ti.Vector([0.0, 0.0, 0.0])
            if self.material[p] == WATER:
                c = self.sep_cell(self.x[p])
                for i, j, k in ti.static(ti.ndrange(3, 3, 3)):
                    q = self.sep_head[c + ti.Vector([i - 1, j - 1, k - 1])]
                    while q >= 0:
                        r = self.x[p] - self.x[q]
                        d2 = r.norm_sqr()
                        # q == p gives d2 == 0; coincident pairs have no direction to part in.
                        if d2 < r0 * r0 and d2 > 1e-12 * r0 * r0:
                            d = ti.sqrt(d2)
                            shift += (0.5 * (r0 - d) / d) * r
                        q = self.sep_next[q]
            self.sep_shift[p] = shift
        for p in range(n):
            if self.material[p] == WATER:
                self.sep_head[self.sep_cell(self.x[p])] = -1
                shift = self.sep_shift[p]
                length = shift.norm()
                if length > 0.5 * r0:  # a particle in a dense clump moves at most this a frame
                    shift *= 0.5 * r0 / length
                x, v = self.project_out(self.x[p] + shift, self.v[p])
                self.x[p] = x
                self.v[p] = v

    @ti.func
    def base_node(self, xp):
        """The lowest of the 3x3x3 grid nodes a particle at `xp` touches."""
        return ti.cast(xp * self.inv_dx + PAD - 0.5, ti.i32)

    @ti.func
    def base_and_weights(self, xp):
        base = self.base_node(xp)
        # A particle outside the padded grid has blown up; clamping keeps memory safe and the
        # driver's blow-up checks report it.
        base = ti.max(ti.min(base, self.nodes - 3), 0)
        fx = xp * self.inv_dx + PAD - ti.cast(base, ti.f32)
        w = [0.5 * (1.5 - fx) ** 2, 0.75 - (fx - 1.0) ** 2, 0.5 * (fx - 0.5) ** 2]
        return base, fx, w

    @ti.func
    def constitutive_update(self, n, dt):
        """Every particle's deformation and Kirchhoff stress for this substep, two at a time: the
        SVDs sand and snow need are chains of square roots, and two run side by side in the time
        of ~1.5 (`svd3_pair`; measured in bench_svd.py). Particles of a group are contiguous, so a
        pair rarely mixes water (which needs no SVD) with another material."""
        eye = ti.Matrix.identity(ti.f32, 3)
        cmax = 0.0
        for q in range((n + 1) // 2):
            p0 = 2 * q
            p1 = ti.min(p0 + 1, n - 1)  # p0 itself at the end of an odd count
            F0 = (eye + dt * self.C[p0]) @ self.F[p0]
            F1 = (eye + dt * self.C[p1]) @ self.F[p1]
            U0, S0, V0, U1, S1, V1 = eye, eye, eye, eye, eye, eye
            if self.material[p0] != WATER or self.material[p1] != WATER:
                U0, S0, V0, U1, S1, V1 = svd3_pair(F0, F1, SVD_MAX_SWEEPS)
            cmax = ti.max(cmax, self.update_particle(p0, dt, F0, U0, S0, V0))
            if p1 != p0:
                cmax = ti.max(cmax, self.update_particle(p1, dt, F1, U1, S1, V1))
        return cmax

    @ti.func
    def update_particle(self, p, dt, F, U, sig, V):
        """Particle p's new deformation and stress, from F = (I + dt C) F_old and its SVD (both
        unused for water); returns its wave speed, for the next substep's CFL bound."""
        m = self.material[p]
        eye = ti.Matrix.identity(ti.f32, 3)
        stress = ti.Matrix.zero(ti.f32, 3, 3)
        if m == WATER:
            J = self.Jp[p] * (1.0 + dt * self.C[p].trace())
            self.Jp[p] = J
            # With tension (J > 1 pulls): dropping it (pressure K J min(J - 1, 0)) gave more
            # clumps after a dam break (14.9% of particles against 10.4%) and lost more volume at
            # rest (1.7% against 1.3%), measured in generator/tests/boundaries.rs' scenes.
            stress = self.la0[WATER] * J * (J - 1.0) * eye
        else:
            if m == SNOW:
                theta = self.snow_theta[None]
                jp = self.Jp[p]
                for d in ti.static(range(3)):
                    new_sig = ti.min(ti.max(sig[d, d], 1.0 - theta[0]), 1.0 + theta[1])
                    jp *= sig[d, d] / new_sig
                    sig[d, d] = new_sig
                self.Jp[p] = jp
                F = U @ sig @ V.transpose()
                h = self.hardening(jp)
                mu, la = self.mu0[SNOW] * h, self.la0[SNOW] * h
                J = sig[0, 0] * sig[1, 1] * sig[2, 2]
                stress = 2.0 * mu * (F - U @ V.transpose()) @ F.transpose() + la * J * (J - 1.0) * eye
            else:  # SAND
                mu, la = self.mu0[SAND], self.la0[SAND]
                eps = ti.Vector([ti.log(ti.max(ti.abs(sig[d, d]), 1e-6)) for d in ti.static(range(3))])
                tr = eps.sum()
                dev = eps - tr / 3.0
                dev_norm = dev.norm()
                if tr >= 0.0:
                    # Stretched: sand carries no tension, project to the cone's tip.
                    eps = ti.Vector([0.0, 0.0, 0.0])
                elif dev_norm > 1e-12:
                    dgamma = dev_norm + (3.0 * la + 2.0 * mu) / (2.0 * mu) * tr * self.sand_alpha[None]
                    if dgamma > 0.0:
                        eps -= dgamma / dev_norm * dev
                sig_new = ti.Matrix.zero(ti.f32, 3, 3)
                tau_diag = ti.Matrix.zero(ti.f32, 3, 3)
                tr_new = eps.sum()
                for d in ti.static(range(3)):
                    sig_new[d, d] = ti.exp(eps[d])
                    tau_diag[d, d] = 2.0 * mu * eps[d] + la * tr_new
                F = U @ sig_new @ V.transpose()
                stress = U @ tau_diag @ U.transpose()
            self.F[p] = F
        self.stress[p] = stress
        return self.wave_speed(p)

    @ti.func
    def p2g(self, n, dt):
        for p in range(n):
            base, fx, w = self.base_and_weights(self.x[p])
            m = self.material[p]
            mass = self.p_vol * self.rho[m]
            mass_mu = mass * self.friction[m]
            affine = (-dt * self.p_vol * 4.0 * self.inv_dx * self.inv_dx) * self.stress[p] + mass * self.C[p]
            # Node base + o gets weight * (mass v + affine (o - fx) dx). With Q = affine dx that is
            # (mass v - Q fx) + o_0 Q_0 + o_1 Q_1 + o_2 Q_2 (Q_d its columns): built up axis by axis,
            # three adds a node instead of a matrix-vector product.
            Q = affine * self.dx
            rest = mass * self.v[p] - Q @ fx
            col = [ti.Vector([Q[0, d], Q[1, d], Q[2, d]]) for d in ti.static(range(3))]
            for i in ti.static(range(3)):
                mv_i = rest + float(i) * col[0]
                for j in ti.static(range(3)):
                    mv_ij = mv_i + float(j) * col[1]
                    w_ij = w[i][0] * w[j][1]
                    for k in ti.static(range(3)):
                        weight = w_ij * w[k][2]
                        momentum = weight * (mv_ij + float(k) * col[2])
                        # Read-modify-write, not `+=`: the loop is serial and Taichi's `+=` is atomic.
                        node = base + ti.Vector([i, j, k])
                        g = self.grid[node]
                        new_m = g[3] + weight * mass
                        self.grid[node] = [
                            g[0] + momentum[0],
                            g[1] + momentum[1],
                            g[2] + momentum[2],
                            new_m,
                            g[4] + weight * mass_mu,
                        ]
                        # Listed when it first gets mass (a zero weight leaves it unlisted, and zero).
                        if g[3] == 0.0 and new_m > 0.0:
                            self.touched[self.n_touched[None]] = node
                            self.n_touched[None] += 1

    @ti.func
    def coulomb(self, v, nrm, mu):
        """Separating contact with Coulomb friction against a surface of outward normal `nrm`:
        an approaching velocity loses its normal part, and its tangential part shrinks by mu
        times the normal speed removed (to zero: sticking)."""
        vn = v.dot(nrm)
        out = v
        if vn < 0.0:
            vt = v - vn * nrm
            vt_norm = vt.norm()
            scale = 0.0
            if vt_norm > 1e-10:
                scale = ti.max(0.0, 1.0 + mu * vn / vt_norm)
            out = vt * scale
        return out

    @ti.func
    def grid_update(self, idx, dt):
        g = self.grid[idx]
        m = g[3]
        if m > 0.0:
            v = ti.Vector([g[0], g[1], g[2]]) / m
            mu = g[4] / m
            v[1] -= dt * self.gravity[None]
            pos = (idx.cast(ti.f32) - PAD) * self.dx
            phi, nrm = self.obstacle_sdf(pos)
            if phi < OBSTACLE_BAND * self.dx:
                v = self.coulomb(v, nrm, mu)
            # Domain walls on the faces of the unit cube: the nodes on a face and beyond it (the
            # next layer inside is a cell away, past OBSTACLE_BAND).
            for d in ti.static(range(3)):
                e = ti.Vector([1.0 if k == d else 0.0 for k in ti.static(range(3))])
                if idx[d] <= PAD:
                    v = self.coulomb(v, e, mu)
                if idx[d] >= self.nodes - PAD - 1:
                    v = self.coulomb(v, -e, mu)
            self.grid[idx] = [v[0], v[1], v[2], m, g[4]]

    @ti.func
    def g2p(self, p, dt):
        base, fx, w = self.base_and_weights(self.x[p])
        # C = 4 / dx sum_o w_o v_o (o - fx)^T = 4 / dx (sum_o w_o v_o o^T - v fx^T). The first
        # term's column d sums w v over the nodes by their offset along axis d (o_d = 1 counts
        # once, 2 twice): per node three adds per axis instead of an outer product.
        by_offset = [ti.Matrix.zero(ti.f32, 3, 3) for _ in ti.static(range(3))]  # [axis][component, o_d]
        for i, j, k in ti.static(ti.ndrange(3, 3, 3)):
            g = self.grid[base + ti.Vector([i, j, k])]
            wv = (w[i][0] * w[j][1] * w[k][2]) * ti.Vector([g[0], g[1], g[2]])
            for c in ti.static(range(3)):
                by_offset[0][c, i] += wv[c]
                by_offset[1][c, j] += wv[c]
                by_offset[2][c, k] += wv[c]
        s = by_offset[0]
        new_v = ti.Vector([s[c, 0] + s[c, 1] + s[c, 2] for c in ti.static(range(3))])
        moment = ti.Matrix.cols(
            [
                ti.Vector([by_offset[d][c, 1] + 2.0 * by_offset[d][c, 2] for c in ti.static(range(3))])
                for d in ti.static(range(3))
            ]
        )
        self.C[p] = (4.0 * self.inv_dx) * (moment - new_v.outer_product(fx))
        x, v = self.project_out(self.x[p] + dt * new_v, new_v)
        self.x[p] = x
        self.v[p] = v
        return v.norm_sqr()

    @ti.func
    def project_out(self, x, v):
        """A particle that G2P moved into an obstacle or past a wall goes back onto its surface,
        along the signed distance's gradient, and loses the velocity that points further in (the
        grid condition acts on nodes, so alone it lets particles rest up to a node layer deep)."""
        xo, vo = x, v
        phi, nrm = self.obstacle_sdf(xo)
        if phi < 0.0:
            xo -= phi * nrm
            vo -= ti.min(vo.dot(nrm), 0.0) * nrm
        for d in ti.static(range(3)):
            if xo[d] < 0.0:
                xo[d] = 0.0
                vo[d] = ti.max(vo[d], 0.0)
            if xo[d] > 1.0:
                xo[d] = 1.0
                vo[d] = ti.min(vo[d], 0.0)
        return xo, vo
