"""Parameter sweeps on Dask distributed (slabtrack.sweep): speed-up, overhead per case, extrapolation.

    python benchmarks/sweep_bench.py [--cases 12] [--trivial 200] [--rounds 2]

1. Speed-up of a 2-worker LocalCluster over the serial in-process run, on this machine (2 cores in
   CI), for real cases: the EN 15461 decay rates of rail and slab (18 bands) and two receptances
   per case, under a second each. Shown without the cluster start (the cluster made once, as a
   long study sees it) and with it (what `slabtrack sweep` pays per invocation), against the same
   cases on a plain process pool (the parallelism the machine gives at that moment: other jobs
   may share its cores).
2. The overhead per case, measured with trivial cases (one receptance at one frequency, about 1 ms):
   the part of a case that does not run in parallel -- the scheduler, the transfer of the task and
   of its record, the client writing the record file -- is
   ``t_o = (T_cluster - T_serial / W) / n`` for n cases on W workers.
3. A paper extrapolation to N machines of c cores from the measured per-case cost t_c, the
   overhead t_o and the start-up T_s of a cluster (processes, imports, stop; measured as the
   difference between a run on its own cluster and one on a running cluster), as Amdahl with a
   serial dispatcher:
   ``T(N) = T_s + n t_o + n t_c / (N c)``, speed-up ``n t_c / T(N)`` over one core, and its
   ceiling ``t_c / t_o`` (the scheduler dispatches at most ``1 / t_o`` cases per second).
Absolute times drift on shared machines; compare the ratios.
"""
import argparse
import multiprocessing
import os
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np


def study(n: int, outputs: dict):
    from slabtrack import sweep
    doc = {"study": {"name": f"bench-{n}"},
           "grid": {"fastener": {"stiffness": [float(x) for x in np.geomspace(20e6, 200e6, n)]}},
           "outputs": outputs}
    return sweep.build_study(doc)


def timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=12, help="real cases (default 12)")
    ap.add_argument("--trivial", type=int, default=200, help="trivial cases for the overhead (default 200)")
    ap.add_argument("--rounds", type=int, default=2, help="interleaved rounds; the best of each is shown (default 2)")
    args = ap.parse_args(argv)

    from distributed import Client

    from slabtrack import sweep

    cores = sweep._cores()
    real = study(args.cases, {"decay_rate": {"which": ["rail", "slab"]},
                              "receptance": {"freqs": [100.0, 1000.0]}})
    trivial = study(args.trivial, {"receptance": {"freqs": [1000.0], "positions": ["midspan"]}})
    warm = study(4, {"receptance": {}})
    workers = 2
    print(f"sweep benchmark: {cores} cores available, LocalCluster of {workers} single-threaded worker processes, "
          f"best of {args.rounds} interleaved rounds")

    times: dict = {}

    def best(name, fn):
        t, out = timed(fn)
        times[name] = min(times.get(name, float("inf")), t)
        return out

    with tempfile.TemporaryDirectory(prefix="slabtrack-sweep-bench-") as tmp:
        tmp = Path(tmp)
        fresh = iter(range(10 ** 6))

        def run(s, sched, **kw):  # a new study directory each time: nothing to resume
            return sweep.run_study(s, tmp / f"run{next(fresh)}", scheduler=sched, plots=False, **kw)

        run(warm, "serial")  # imports and first calls out of the timings
        # The baseline: the same cases on a plain process pool of as many processes (no Dask, no
        # records): what this machine gives in parallel at that moment (other jobs may share it).
        tasks = [dict(c.task, cache_dir=None, out=os.fspath(tmp / "pool")) for c in real.cases]
        pool = ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"))
        list(pool.map(sweep.run_case, [dict(t, outputs=warm.outputs) for t in tasks[:4]]))
        cluster = best("start", lambda: sweep.local_cluster(workers))
        client = Client(cluster)
        try:
            best("warm", lambda: run(warm, client))  # the workers' first imports and calls
            for _ in range(args.rounds):
                best("serial", lambda: run(real, "serial"))
                table = best("cluster", lambda: run(real, client))
                assert (table["status"] == "ok").all(), table["error"]
                best("pool", lambda: list(pool.map(sweep.run_case, tasks)))
                best("trivial_serial", lambda: run(trivial, "serial"))
                best("trivial_cluster", lambda: run(trivial, client))
        finally:
            client.close()
            best("close", cluster.close)
            pool.shutdown()
        for _ in range(max(1, args.rounds - 1)):
            best("own_cluster", lambda: run(real, None, n_workers=workers))
    t_serial, t_cluster, t_pool = times["serial"], times["cluster"], times["pool"]
    t_start, t_warm, t_close, t_default = times["start"], times["warm"], times["close"], times["own_cluster"]
    ts_triv, tc_triv = times["trivial_serial"], times["trivial_cluster"]

    n = args.cases
    t_case = t_serial / n
    print(f"real cases ({n}: decay rates of rail and slab in 18 bands + 2 receptances): "
          f"serial {t_serial:.2f} s ({t_case * 1e3:.0f} ms per case)")
    print(f"  {workers} workers, cluster already running: {t_cluster:.2f} s, speed-up {t_serial / t_cluster:.2f}x; "
          f"a plain pool of {workers} processes: {t_pool:.2f} s, {t_serial / t_pool:.2f}x (ideal {min(workers, cores)}x; "
          f"load average {os.getloadavg()[0]:.1f} on {cores} cores)")
    t_s = max(t_default - t_cluster, t_start)
    print(f"  {workers} workers, run_study starting and stopping its own cluster: {t_default:.2f} s, "
          f"speed-up {t_serial / t_default:.2f}x (cluster start {t_start:.2f} s, first tasks importing slabtrack "
          f"{t_warm:.2f} s, stop {t_close:.2f} s: T_s = {t_s:.2f} s per invocation)")
    m = args.trivial
    t_triv = ts_triv / m
    t_over = max((tc_triv - ts_triv / workers) / m, 0.0)
    print(f"trivial cases ({m}: one receptance at 1 kHz): serial {t_triv * 1e3:.2f} ms per case, on the cluster "
          f"{tc_triv / m * 1e3:.2f} ms per case")
    print(f"  overhead per case (scheduler, transfers, record file; not parallel): t_o = {t_over * 1e3:.2f} ms "
          f"= {t_over / t_case * 100:.1f} % of a real case")

    print(f"extrapolation (paper): N machines x c = {max(cores, 1)} cores, T(N) = T_s + n t_o + n t_c / (N c), "
          f"T_s = {t_s:.1f} s, t_o = {t_over * 1e3:.2f} ms")
    c = max(cores, 1)
    for label, tc, n_cases in ((f"these cases, t_c = {t_case * 1e3:.0f} ms", t_case, 1000),
                               ("a 1 s full-vehicle co-simulation, t_c = 10 s (README)", 10.0, 1000)):
        ceiling = tc / t_over if t_over > 0 else float("inf")
        cells = []
        for N in (1, 2, 4, 8, 16, 32, 64, 128):
            T = t_s + n_cases * t_over + n_cases * tc / (N * c)
            cells.append(f"N={N}: {n_cases * tc / T:.0f}x")
        print(f"  {n_cases} cases of {label}, speed-up over one core: " + ", ".join(cells)
              + f"; ceiling t_c/t_o = {ceiling:.0f}x")


if __name__ == "__main__":
    main()
