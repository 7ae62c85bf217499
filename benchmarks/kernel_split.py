"""Per-kernel time of one step and of one rebuild, on the side-by-side case's state (issue 16.3).

    python3 benchmarks/kernel_split.py                      # 106,800 beads, 0.05 s into the free-fall settle
    python3 benchmarks/kernel_split.py --size 10680 --settle-s 0.3

Runs the side-by-side case (``benchmarks/liggghts_side_by_side.py``: the thesis' 32 mm wedge, Hertz + history +
CDT; 106,800 beads = ten times deeper) for ``--settle-s`` on one thread, then calls the step's kernels on that
state ``--repeat`` times each and reports ms per call and ns per particle: the pair loop
(:func:`dem.forces.pair_forces`), the same with the springs not read (``history=False``: the floor of any saving
on spring loads), the walls' pass with the reduction and the second half kick
(:func:`dem.forces.walls_reduce_kick`), the first half kick and drift (:func:`dem.integrate.kick_drift`), and a
whole rebuild (``Simulation._rebuild``) with its parts (cProfile). Run it on a quiet machine; the kernels mutate
the state, so the numbers are timings, not physics. Prints a Markdown report (no file: a diagnostic).
"""
from __future__ import annotations

import argparse
import cProfile
import io
import pstats
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import liggghts_side_by_side as sbs  # noqa: E402

SIZES = {1000: ["particles.count=1000"], 10680: [],
         106800: ["geometry.depth_m=0.32", "particles.count=106800"]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--size", type=int, default=106800, choices=sorted(SIZES))
    ap.add_argument("--settle-s", type=float, default=0.05)
    ap.add_argument("--repeat", type=int, default=30)
    a = ap.parse_args(argv)
    import numba

    import dem
    from dem.forces import pair_forces, walls_reduce_kick
    from dem.integrate import kick_drift
    from dem.simulation import Simulation, warmup

    warmup()
    numba.set_num_threads(1)
    sims = []

    class Captured(Simulation):
        def __init__(self, *args, **kw):
            super().__init__(*args, **kw)
            sims.append(self)

    dem.Simulation = Captured  # the runner imports dem.Simulation at run time
    case = sbs._case(sbs.DEFAULT_CASE, 1, a.settle_s, 0.001, SIZES[a.size] + ["contact.cdt_limiter=false"])
    with tempfile.TemporaryDirectory() as tmp:
        sbs.run_ours(case, 1, Path(tmp) / "run")
    sim = sims[-1]
    s, W = sim.state, sim.walls
    pair_args = [sim.bounds, s.position_m, s.velocity_m_s, s.angular_velocity_rad_s, s.radius_m, s.mass_kg,
                 s.inertia_kg_m2, s.material, s.alive, sim.nl, sim.nl_count, sim.shift, sim.hist_t, sim.hist_r,
                 *sim._tabs, sim._model_i, sim._roll_i, sim.history, sim.v_char, sim.dt, sim.fbuf, sim.tbuf,
                 sim._pair_diag, sim._cdt_cap, sim._uniform_material, sim._mono, *sim._pair_scratch]
    no_springs = list(pair_args)
    no_springs[14 + len(sim._tabs) + 2] = False

    def walls():
        walls_reduce_kick(sim.bounds_walls, s.position_m, s.velocity_m_s, s.angular_velocity_rad_s, s.force_n,
                          s.torque_n_m, s.radius_m, s.mass_kg, s.inertia_kg_m2, s.material, s.alive, sim.fbuf,
                          sim.tbuf, sim.wl_tri, sim.wl_code, sim.wl_count, sim.shift, W.verts, W.tris, W.topo_tris,
                          W.tri_mesh, W.edge_nb, W.vt_start, W.vt_tris, W.mesh_active, W.mesh_vel, W.mesh_mat,
                          W.mesh_one_sided, sim.wh_n, sim.wh_t, sim.wh_r, sim.wh_touch, *sim._tabs, sim._model_i,
                          sim._roll_i, sim.history, sim.v_char, 1e-300, sim.gravity, sim._wall_diag, sim._mesh_force,
                          sim._cdt_cap, False, sim.x_ref, s.exit_time_s, sim.exit_z, sim.remove_z, sim.time_s,
                          sim._kd_out)

    def kick():
        kick_drift(sim.bounds_even, s.position_m, s.velocity_m_s, s.angular_velocity_rad_s, s.force_n * 0.0,
                   s.torque_n_m * 0.0, s.mass_kg, s.inertia_kg_m2, s.alive, sim.x_ref, s.exit_time_s, sim.exit_z,
                   sim.remove_z, sim.time_s, 1e-300, sim._kd_out)

    rows = []
    for name, fn in (("pair loop", lambda: pair_forces(*pair_args)),
                     ("pair loop, springs not read", lambda: pair_forces(*no_springs)),
                     ("walls + reduction + second half kick", walls), ("first half kick + drift", kick)):
        fn()
        t0 = time.perf_counter()
        for _ in range(a.repeat):
            fn()
        dt = (time.perf_counter() - t0) / a.repeat
        rows.append(f"| {name} | {dt * 1e3:.2f} | {dt / s.n * 1e9:.1f} |")
    sim._rebuild()
    prof = cProfile.Profile()
    t0 = time.perf_counter()
    prof.enable()
    for _ in range(max(a.repeat // 3, 1)):
        sim._rebuild()
    prof.disable()
    per = (time.perf_counter() - t0) / max(a.repeat // 3, 1)
    rows.append(f"| rebuild (Python loop's) | {per * 1e3:.2f} | {per / s.n * 1e9:.1f} |")
    out = io.StringIO()
    pstats.Stats(prof, stream=out).sort_stats("tottime").print_stats(6)
    print(f"# Kernel split: {s.n} beads, {a.settle_s:g} s into the settle, one thread\n")
    print(f"list entries {int(sim.nl_count[:s.n].sum())}, contacts {int(sim._pair_diag[:, 2].sum())}, "
          f"wall-list entries {int(sim.wl_count[:s.n].sum())}, rebuilds so far {sim.n_rebuilds}\n")
    print("| kernel | ms per call | ns per particle |\n| --- | --- | --- |")
    print("\n".join(rows))
    print("\nrebuild parts (cProfile, tottime):\n```\n" + out.getvalue().strip() + "\n```")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
