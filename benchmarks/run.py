"""Benchmarks of the track core, printed as ratios against baselines run in the same process.

    make bench            (or: python benchmarks/run.py)

1. C++ (benchmarks/bench_core.cpp, built by the same CMake build): stationary receptance over 1000
   frequencies, and its speed-up over the brute-force spectral series at equal accuracy; the
   moving-load harmonics and envelope at one frequency.
2. C++ (benchmarks/bench_fmu.cpp): the FMU's kernel, cold and from the cache, and its internal
   step against a naive direct convolution.
3. Python: speed-up of the product over the independent FE model of the tests
   (tests/python/fe_track.py) at equal accuracy, on the default track.
4. Python (benchmarks/fmu_rtf.py): the real-time factor of one FMU driven through fmpy at a
   20 kHz internal rate.
5. Python (benchmarks/cosim_bench.py): wall time per simulated second of the default co-simulation
   (full vehicle, 8 FMUs), split into FMU, vehicle and loop, against plain casadi calls.
6. Python (benchmarks/can_bench.py): round-trip latency and step rate of the CAN bridge over the
   virtual bus, against the direct run.
7. Python (benchmarks/sweep_bench.py): parameter sweeps on Dask distributed: speed-up of 2 workers
   over the serial run, the overhead per case, and an extrapolation to N machines.
Absolute times drift on shared machines; compare the ratios.
"""
import glob
import os
import subprocess
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)


def run_cpp(name="bench_core", *args):
    exes = sorted(glob.glob(os.path.join(ROOT, "build", "*", name)), key=os.path.getmtime)
    if not exes:
        print(f"{name} not built (run make install first)")
        return
    subprocess.run([exes[-1], *args], check=True)


def run_fe_ratio():
    sys.path.insert(0, os.path.join(ROOT, "tests", "python"))
    from fe_track import FETrack
    from slabtrack import Track

    track = Track.default()
    L = track.cell_length
    freqs = np.geomspace(20.0, 5000.0, 60)
    n_cells = 31
    j0 = n_cells // 2
    x_local = 3.55
    fe = FETrack(track.spec.to_dict(), n_cells=n_cells, extra_nodes=[j0 * L + x_local])
    t0 = time.perf_counter()
    ref, _ = fe.frequency_response(j0 * L + x_local, freqs, x_rail=[j0 * L + x_local])
    t_fe = time.perf_counter() - t0
    # The FE model is converged to about 3e-4 (mesh) and 1.5e-3 (length, absorbing ends); run the
    # product at a tolerance of the same order and at its default.
    for tol in (1e-4, 1e-9):
        t0 = time.perf_counter()
        prod = track._model.rail_receptance(x_local, np.array([x_local]), freqs, tol)
        t_p = time.perf_counter() - t0
        err = np.max(np.abs(prod[:, 0] - ref[:, 0]) / np.abs(ref[:, 0]))
        print(f"FE ({n_cells} cells, {fe.n_dof} DOFs) vs product (rel_tol {tol:g}), {freqs.size} frequencies: "
              f"{t_fe:.2f} s vs {t_p:.3f} s, speed-up {t_fe / t_p:.0f}x; max difference {err:.1e}")


if __name__ == "__main__":
    run_cpp("bench_core")
    run_cpp("bench_fmu")
    run_fe_ratio()
    subprocess.run([sys.executable, os.path.join(HERE, "fmu_rtf.py")], check=True)
    subprocess.run([sys.executable, os.path.join(HERE, "cosim_bench.py")], check=True)
    subprocess.run([sys.executable, os.path.join(HERE, "can_bench.py")], check=True)
    subprocess.run([sys.executable, os.path.join(HERE, "sweep_bench.py")], check=True)
