"""Parameter studies on Dask distributed (slabtrack.sweep, `slabtrack sweep`).

What the issue asks to be shown: a small study on a 2-worker LocalCluster gives the same numbers as
the same cases run serially in this process; a case that raises is recorded and the others finish;
an interrupted study resumes without recomputing; nothing listens on or sends to an address outside
loopback. Also: kernels are built once per parameter hash and loaded by the other cases, bad study
files fail before anything runs with the key named, the example study loads, and the noise outputs
agree with the noise tool run on the same co-simulation.

The co-simulations are kept cheap: the single wheel for 20-50 ms, with a coarse kernel (internal
step 0.4 ms, 20 phases, 10 harmonics; about 3 s to build on one core).
"""
import ipaddress
import json
import os
import re
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from slabtrack import TrackSpec, sweep
from slabtrack.cli import main
from slabtrack.errors import ParameterError

ROOT = Path(__file__).resolve().parents[2]

#: A cheap kernel for the co-simulations of the tests (see the module docstring).
FAST_KERNEL = """
fmu_settings.internal_step = 4e-4
fmu_settings.kernel_phases = 20
fmu_settings.kernel_harmonics = 10
"""

#: Eight cases: two pad stiffnesses (two kernels) x two roughness levels x two roughness seeds.
STUDY_8 = f"""
[study]
name = "eight"

[base]
{FAST_KERNEL}

[simulate]
vehicle = "wheel"
duration = 0.02

[grid]
fastener.stiffness = [40e6, 80e6]
roughness.offset_db = [0.0, 6.0]
roughness.seed = [1, 2]

[outputs]
receptance = {{ freqs = [100, 1000], positions = ["midspan", "fastener"] }}
decay_rate = {{ which = ["rail", "slab"], bands = [250, 1000], scalar_bands = [250, 1000] }}
contact_force = {{ fmin = 50, fmax = 1000 }}
"""

#: Track analyses only, no co-simulation: a few hundred ms per case.
CHEAP = """
[grid]
fastener.stiffness = [30e6, 45e6, 60e6, 90e6, 120e6]
slab.thickness = [0.19, 0.21]

[outputs]
receptance = { freqs = [100, 1000] }
decay_rate = { which = ["rail", "slab"] }
"""


def write(path: Path, text: str) -> Path:
    path.write_text(textwrap.dedent(text), encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def shared_cache(tmp_path_factory):
    """One kernel cache for the tests that do not test the cache itself (builds each kernel once)."""
    return tmp_path_factory.mktemp("sweep-cache")


def output_columns(table: pd.DataFrame) -> list:
    meta = table.attrs["sweep"]
    return meta["scalar_outputs"] + meta["array_outputs"]


def assert_same_numbers(a: pd.DataFrame, b: pd.DataFrame) -> None:
    """Bit-for-bit equality of every output (scalar and list columns) and parameter."""
    assert list(a["case_id"]) == list(b["case_id"])
    cols = output_columns(a)
    assert cols == output_columns(b) and cols
    for col in cols + list(a.attrs["sweep"]["varied"]):
        for i, (x, y) in enumerate(zip(a[col], b[col])):
            assert np.array_equal(np.asarray(x, dtype=float), np.asarray(y, dtype=float)), (col, i, x, y)


# ----------------------------------------------------------------------------- cluster == serial, caching


def test_two_worker_cluster_gives_the_serial_numbers_and_builds_each_kernel_once(tmp_path):
    study = sweep.load_study(write(tmp_path / "eight.toml", STUDY_8))
    assert len(study) == 8 and study.design == "grid"
    serial = sweep.run_study(study, tmp_path / "serial", scheduler="serial")
    cluster = sweep.run_study(study, tmp_path / "cluster", n_workers=2)

    for table in (serial, cluster):
        s = table.attrs["summary"]
        assert (s["ok"], s["failed"], s["pending"], s["ran"]) == (8, 0, 0, 8), table[["status", "error"]]
    assert_same_numbers(serial, cluster)
    info = cluster.attrs["cluster"]
    assert info["kind"] == "local" and len(info["workers"]) == 2

    # Kernels: one per pad stiffness, built by the first case of each and loaded by the other three.
    # The cache holds exactly two kernel files; a loaded kernel initializes far faster than a built one.
    for name, table in (("serial", serial), ("cluster", cluster)):
        s = table.attrs["summary"]
        assert (s["kernel_cache_misses"], s["kernel_cache_hits"]) == (2, 6), name
        assert len(list((tmp_path / name / "cache").glob("kernel-*.bin"))) == 2
        for stiffness, group in table.groupby("fastener.stiffness"):
            assert list(group["kernel_cache_hit"]) == [False, True, True, True], (name, stiffness)
        built = table.loc[~table["kernel_cache_hit"].astype(bool), "fmu_init_s"]
        loaded = table.loc[table["kernel_cache_hit"].astype(bool), "fmu_init_s"]
        assert loaded.max() < 0.2 * built.min(), (name, list(built), list(loaded))

    # The table on disk is the returned one, with units and the axes of the spectra.
    disk = pd.read_parquet(tmp_path / "cluster" / "results.parquet")
    assert len(disk) == 8 and list(disk["status"]) == ["ok"] * 8
    import pyarrow.parquet as pq
    meta = json.loads(pq.read_schema(tmp_path / "cluster" / "results.parquet").metadata[b"slabtrack_sweep"])
    assert meta["units"]["receptance_midspan_100Hz_m_per_N"] == "m/N"
    assert meta["axes"]["decay_rate_rail_dB_per_m"] == {"band_Hz": [250.0, 1000.0]}
    assert np.array_equal(np.stack(disk["decay_rate_slab_dB_per_m"]), np.stack(cluster["decay_rate_slab_dB_per_m"]))

    # Plots: each scalar output against the parameters, and the sensitivity ranking.
    pngs = {p.name for p in (tmp_path / "cluster" / "plots").glob("*.png")}
    assert pngs == {f"{o}.png" for o in meta["scalar_outputs"]} | {"sensitivity.png"}
    sens = pd.read_csv(tmp_path / "cluster" / "sensitivity.csv")
    row = sens.set_index(["output", "parameter"])
    # The receptances do not depend on the roughness at all, and fall with the pad stiffness at 100 Hz.
    assert row.loc[("receptance_midspan_100Hz_m_per_N", "roughness.offset_db"), "swing"] == 0.0
    assert row.loc[("receptance_midspan_100Hz_m_per_N", "fastener.stiffness"), "rank"] == 1
    assert row.loc[("receptance_midspan_100Hz_m_per_N", "fastener.stiffness"), "elasticity"] < -0.5
    # The wheel/rail contact is nearly linear at this roughness: +6 dB of roughness, about +6 dB of
    # force, i.e. an elasticity of the force power to the roughness amplitude of about 2.
    e = row.loc[("contact_force_level_dB", "roughness.offset_db"), "elasticity"]
    assert 1.7 < e < 2.3, e
    assert row.loc[("contact_force_level_dB", "roughness.offset_db"), "rank"] == 1


# ----------------------------------------------------------------------------- failure isolation


def test_a_failing_case_is_recorded_and_the_others_finish(tmp_path, shared_cache):
    # 800 m/s passes the parameter checks (load.speed >= 0) but is above the track's critical speed
    # (771 m/s): the FMU refuses it at initialization, i.e. only when the case runs.
    text = STUDY_8.split("[grid]")[0] + """
    [list]
    load.speed = [83.33, 800.0, 83.33]
    roughness.offset_db = [0.0, 0.0, 6.0]

    [outputs]
    receptance = { freqs = [100] }
    contact_force = { fmax = 1000 }
    """
    study = sweep.load_study(write(tmp_path / "failing.toml", text))
    table = sweep.run_study(study, tmp_path / "out", n_workers=2, cache_dir=shared_cache)
    assert list(table["status"]) == ["ok", "failed", "ok"]
    error = table.loc[1, "error"]
    assert "critical speed" in error and "speed" in error, error
    assert np.isnan(table.loc[1, "contact_force_level_dB"]) and np.isfinite(table.loc[[0, 2], "contact_force_level_dB"]).all()
    record = json.loads((tmp_path / "out" / "cases" / f"{table.loc[1, 'case_id']}.json").read_text())
    assert record["status"] == "failed" and record["error"] == error and "Traceback" in record["traceback"]
    assert table.attrs["summary"]["failed"] == 1
    # A rerun skips the finished cases and retries the failed one (unless told not to).
    again = sweep.run_study(study, tmp_path / "out", n_workers=2, cache_dir=shared_cache, plots=False)
    assert (again.attrs["summary"]["ran"], again.attrs["summary"]["skipped"]) == (1, 2)
    assert again.loc[1, "status"] == "failed"
    kept = sweep.run_study(study, tmp_path / "out", scheduler="serial", retry_failed=False, plots=False)
    assert (kept.attrs["summary"]["ran"], kept.attrs["summary"]["skipped"]) == (0, 3)


# ----------------------------------------------------------------------------- resume


def test_a_killed_study_resumes_without_recomputing(tmp_path):
    path = write(tmp_path / "cheap.toml", CHEAP)
    out = tmp_path / "out"
    env = dict(os.environ)
    proc = subprocess.Popen([sys.executable, "-m", "slabtrack", "sweep", os.fspath(path), "--out", os.fspath(out),
                             "--scheduler", "serial", "--no-progress", "--no-plots"], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 60
    records = out / "cases"
    while time.monotonic() < deadline and proc.poll() is None:
        if records.is_dir() and len(list(records.glob("*.json"))) >= 3:
            break
        time.sleep(0.005)
    proc.send_signal(signal.SIGKILL)  # no chance to clean up: only the atomic record files protect us
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == -signal.SIGKILL, err.decode()
    before = {p.name: p.read_bytes() for p in records.glob("*.json")}
    assert 3 <= len(before) < 10, f"the study was not interrupted midway ({len(before)} of 10 cases done)"
    for text in before.values():
        assert json.loads(text)["status"] == "ok"

    table = sweep.run_study(path, out, scheduler="serial", plots=False)
    s = table.attrs["summary"]
    assert (s["skipped"], s["ran"], s["ok"]) == (len(before), 10 - len(before), 10), (s, sorted(before))
    for name, text in before.items():  # the finished cases were not run again
        assert (records / name).read_bytes() == text
    # ... and the rerun's numbers for them are those of the interrupted run.
    for rec in map(json.loads, before.values()):
        row = table[table["case_id"] == rec["case_id"]].iloc[0]
        assert row["receptance_midspan_1000Hz_m_per_N"] == rec["scalars"]["receptance_midspan_1000Hz_m_per_N"]
    # A third run has nothing to do.
    assert sweep.run_study(path, out, scheduler="serial", plots=False).attrs["summary"]["ran"] == 0


# ----------------------------------------------------------------------------- loopback only


_AUDIT_PRELOAD = '''
"""Dask worker preload of test_sweep: logs every socket bind/connect/sendto of the worker process."""
import json, os, sys

_LOG = os.environ["SLABTRACK_SWEEP_AUDIT_LOG"]


def _hook(event, args):
    if event in ("socket.bind", "socket.connect", "socket.sendto", "socket.sendmsg") and len(args) > 1:
        address = args[-1]
        if isinstance(address, tuple):
            with open(_LOG, "a") as fh:
                fh.write(json.dumps({"pid": os.getpid(), "event": event, "address": list(address)[:2]}) + "\\n")


sys.addaudithook(_hook)
'''

_test_process_audit = {"on": False, "events": []}


def _audit_test_process(event, args):
    if _test_process_audit["on"] and event in ("socket.bind", "socket.connect", "socket.sendto", "socket.sendmsg"):
        if len(args) > 1 and isinstance(args[-1], tuple):
            _test_process_audit["events"].append({"pid": os.getpid(), "event": event, "address": list(args[-1])[:2]})


def _is_loopback(host) -> bool:
    if host in ("localhost",):
        return True
    try:
        ip = ipaddress.ip_address(host)
    except ValueError:
        return False
    if isinstance(ip, ipaddress.IPv6Address) and ip.ipv4_mapped is not None:
        ip = ip.ipv4_mapped
    return ip.is_loopback


def _inet_sockets(proc):
    import psutil
    try:
        conns = proc.net_connections(kind="inet")
    except (psutil.NoSuchProcess, psutil.AccessDenied, psutil.ZombieProcess):
        return []
    return [(proc.pid, c.laddr, c.raddr, c.status) for c in conns]


def test_nothing_listens_on_or_sends_to_an_address_outside_loopback(tmp_path, monkeypatch):
    import dask
    import psutil

    preload = write(tmp_path / "audit_preload.py", _AUDIT_PRELOAD)
    log = tmp_path / "audit.log"
    log.touch()
    monkeypatch.setenv("SLABTRACK_SWEEP_AUDIT_LOG", os.fspath(log))
    sys.addaudithook(_audit_test_process)  # audit hooks cannot be removed: this one is off outside the test
    me = psutil.Process()
    baseline = {(c.laddr, c.raddr) for c in me.net_connections(kind="inet")}
    study = sweep.load_study(write(tmp_path / "cheap.toml", CHEAP.replace('which = ["rail", "slab"]',
                                                                          'bands = [250, 1000]')))
    result, seen = {}, []

    def run():
        try:
            result["table"] = sweep.run_study(study, tmp_path / "out", n_workers=2, plots=False)
        except BaseException as exc:  # noqa: BLE001 - reported below
            result["error"] = exc

    _test_process_audit.update(on=True, events=[])
    try:
        with dask.config.set({"distributed.worker.preload": [os.fspath(preload)]}):
            thread = threading.Thread(target=run)
            thread.start()
            while thread.is_alive():  # sample every inet socket of this process and its children
                for proc in [me] + me.children(recursive=True):
                    for pid, laddr, raddr, status in _inet_sockets(proc):
                        if pid == me.pid and (laddr, raddr) in baseline:
                            continue  # opened before the study (by another test): not the cluster's
                        seen.append((pid, laddr, raddr, status))
                time.sleep(0.02)
            thread.join()
    finally:
        _test_process_audit["on"] = False
    assert "error" not in result, result.get("error")
    table = result["table"]
    assert table.attrs["summary"]["ok"] == 10

    # The addresses the cluster reports.
    info = table.attrs["cluster"]
    assert len(info["workers"]) == 2 and info["dashboard"] is False
    for address in [info["scheduler"]] + info["workers"]:
        host = re.match(r"tcp://\[?([^\]/]+?)\]?:\d+$", address).group(1)
        assert _is_loopback(host), address
    # Every socket seen while the cluster ran: listening ones (scheduler, nannies, workers) and
    # connections, in this process and in the worker processes.
    children = {pid for pid, *_ in seen if pid != me.pid}
    assert len(children) >= 2, seen
    assert any(status == psutil.CONN_LISTEN for *_, status in seen)
    assert any(raddr for _, _, raddr, _ in seen)
    outside = [s for s in seen if not _is_loopback(s[1].ip) or (s[2] and not _is_loopback(s[2].ip))]
    assert not outside, outside
    # Every bind / connect / sendto, from the audit hooks of this process and of the workers.
    events = _test_process_audit["events"] + [json.loads(line) for line in log.read_text().splitlines()]
    assert any(e["pid"] != os.getpid() for e in events), "the workers' audit hook did not run"
    assert any(e["event"] == "socket.bind" for e in events) and any(e["event"] == "socket.connect" for e in events)
    outside = [e for e in events if not _is_loopback(e["address"][0])]
    assert not outside, outside


# ----------------------------------------------------------------------------- noise outputs


def _fake_radiation_build(calls):
    """A stand-in for RadiationTable.build (121 BEM solves per section, minutes on a loaded CI
    machine; the BEM itself is tested in test_bem.py / test_noise.py): records how it is called
    (the recipe, and the meshed section at 1 kHz) and returns a smooth table that depends on it."""
    from slabtrack.noise import RadiationTable

    def build(cls, name, section_for, ke_max, n=120, c=343.0, rho=1.21, ground="rigid",
              directivity_freqs=(250.0, 1000.0, 4000.0), progress=None, multiplier=1.0, **extra):
        sec, vn = section_for(1000.0)
        calls.append({"name": name, "ke_max": ke_max, "n": n, "c": c, "rho": rho, "ground": ground,
                      "directivity_freqs": tuple(directivity_freqs), "multiplier": multiplier,
                      "nodes": sec.nodes.copy(), "vn": np.asarray(vn).copy(), "extra": sorted(extra)})
        ke = np.concatenate([[0.0], np.geomspace(ke_max / 300.0, ke_max, n)])
        power = multiplier * 1e-3 * ke ** 2 / (1.0 + ke ** 2) * (2.0 if name == "slab" else 1.0)
        angles = np.linspace(0.0, np.pi, 181)
        dfreq = np.asarray(directivity_freqs, dtype=float)
        return cls(name, ke, power, c, rho, dfreq, angles, np.ones((dfreq.size, angles.size)))

    return classmethod(build)


def test_sound_power_and_passby_are_the_noise_tool_on_the_case_and_reuse_the_radiation_tables(
        tmp_path, shared_cache, monkeypatch):
    from slabtrack.noise import RadiationTable, noise_from_results

    calls = []
    monkeypatch.setattr(RadiationTable, "build", _fake_radiation_build(calls))
    # One band, 630 Hz: wavelengths of 0.13 m at 300 km/h, where the roughness (not the
    # fastener-passing excitation at multiples of 128 Hz) drives the contact force.
    text = f"""
    [base]
    {FAST_KERNEL}

    [simulate]
    vehicle = "wheel"
    duration = 0.05

    [list]
    roughness.offset_db = [0.0, 6.0]

    [outputs]
    sound_power = {{ fmin = 630, fmax = 630, points_per_band = 1 }}
    passby = {{ fmin = 630, fmax = 630, points_per_band = 1 }}
    """
    study = sweep.load_study(write(tmp_path / "noise.toml", text))
    sweep._RADIATION_MEMO.clear()
    cache = shared_cache  # the kernel of test_a_failing_case... (same track, speed and settings)
    table = sweep.run_study(study, tmp_path / "out", scheduler="serial", cache_dir=cache, plots=False)
    assert list(table["status"]) == ["ok", "ok"], list(table["error"])
    assert list(table["radiation_cache_hit"]) == [False, True]  # built once for the slab section
    assert [c["name"] for c in calls] == ["rail", "slab"]
    # The noise tool on the kept co-simulation of case 0, building its tables itself: the same
    # recipe (sections, k_e range, rails counted twice), so the same levels to the last digit.
    direct = noise_from_results(tmp_path / "out" / "runs" / table.loc[0, "case_id"], points_per_band=1,
                                band_range=(630.0, 630.0))
    assert len(calls) == 4
    for mine, theirs in zip(calls[:2], calls[2:]):
        assert mine.keys() == theirs.keys()
        for k in mine:
            assert np.array_equal(np.asarray(mine[k]), np.asarray(theirs[k])), k
    for part in ("rail", "slab", "total"):
        assert table.loc[0, f"sound_power_{part}_dBA"] == direct["LwA_dB"][part]
        assert table.loc[0, f"sound_power_{part}_dB"] == list(direct["Lw_dB"][part])
    for pos, pb in direct["passby"].items():
        assert table.loc[0, f"passby_LpAeq_Tp_{pos}_dBA"] == pb["LpAeq_Tp"]
        assert table.loc[0, f"passby_TEL_{pos}_dBA"] == pb["TEL"]
    # A linear chain: +6 dB of roughness gives about +6 dB of force, sound power and pass-by level.
    assert table["sound_power_total_dBA"].diff().iloc[1] == pytest.approx(6.0, abs=0.5)
    assert table["passby_LpAeq_Tp_7.5m_dBA"].diff().iloc[1] == pytest.approx(6.0, abs=0.5)
    # A fresh worker (memory cache empty) loads the tables from the study's cache directory.
    sweep._RADIATION_MEMO.clear()
    spec = TrackSpec.from_dict(study.cases[0].task["track"])
    tables, hit = sweep._radiation_tables(spec, (630.0, 630.0), os.fspath(cache))
    assert hit and len(calls) == 4 and len(list((cache / "radiation").glob("radiation-*.npz"))) == 1
    assert spec["slab.thickness"] == TrackSpec.default()["slab.thickness"]
    for name in ("rail", "slab"):
        for f in ("ke", "power", "directivity_freqs", "angles", "directivity"):
            assert np.array_equal(getattr(tables[name], f), getattr(direct["tables"][name], f)), (name, f)


# ----------------------------------------------------------------------------- bad study files


GOOD_GRID = "[grid]\nfastener.stiffness = [40e6, 80e6]\n"
GOOD_OUT = "[outputs]\nreceptance = {}\n"
COSIM_OUT = "[outputs]\ncontact_force = {}\n[simulate]\nvehicle = 'wheel'\nduration = 0.02\n"

BAD_STUDIES = [
    ("[studdy]\nname = 'x'\n" + GOOD_GRID + GOOD_OUT, "studdy"),
    ("[study]\nnmae = 'x'\n" + GOOD_GRID + GOOD_OUT, "study.nmae"),
    ("[grid]\nfastener.stifness = [1e7, 2e7]\n" + GOOD_OUT, "grid.fastener.stifness"),
    ("[grid]\nfoo.bar = [1, 2]\n" + GOOD_OUT, "grid.foo.bar"),
    ("[grid]\nfastener.stiffness = [-1e6, 6e7]\n" + GOOD_OUT, "grid.fastener.stiffness"),  # the core's check
    ("[grid]\nfastener.spacing = [0.0, 0.6]\n" + GOOD_OUT, "grid.fastener.spacing"),  # params.py's check
    ("[grid]\nfastener.stiffness = ['soft', 'hard']\n" + GOOD_OUT, "grid.fastener.stiffness"),
    ("[grid]\nfastener.stiffness = []\n" + GOOD_OUT, "grid.fastener.stiffness"),
    ("[grid]\nfastener.stiffness = 6e7\n" + GOOD_OUT, "grid.fastener.stiffness"),
    ("[grid]\nfastener.stiffness = [6e7, 6e7]\n" + GOOD_OUT, "grid.fastener.stiffness"),
    ("[grid]\n" + GOOD_OUT, "grid"),
    (GOOD_OUT, "grid"),
    ("[list]\nfastener.stiffness = [4e7, 8e7]\nfastener.loss_factor = [0.2]\n" + GOOD_OUT, "list.fastener.loss_factor"),
    ("[list]\nfastener.stiffness = [4e7, 4e7]\n" + GOOD_OUT, "list"),
    (GOOD_GRID + "[list]\nfastener.stiffness = [4e7]\n" + GOOD_OUT, "list.fastener.stiffness"),
    ("[base]\nrail.EE = 1.0\n" + GOOD_GRID + GOOD_OUT, "base.rail.EE"),
    ("[base]\ntrack = 'no_such_track.json'\n" + GOOD_GRID + GOOD_OUT, "base.track"),
    ("[base]\nslab.length = -1.0\n" + GOOD_GRID + GOOD_OUT, "base.slab.length"),
    (GOOD_GRID, "outputs"),
    (GOOD_GRID + "[outputs]\nreceptanse = {}\n", "outputs.receptanse"),
    (GOOD_GRID + "[outputs]\nreceptance = { freq = [100] }\n", "outputs.receptance.freq"),
    (GOOD_GRID + "[outputs]\nreceptance = { freqs = [-100] }\n", "outputs.receptance.freqs[0]"),
    (GOOD_GRID + "[outputs]\nreceptance = { positions = ['middle'] }\n", "outputs.receptance.positions[0]"),
    (GOOD_GRID + "[outputs]\ndecay_rate = { bands = [250, 1000], scalar_bands = [500] }\n",
     "outputs.decay_rate.scalar_bands[0]"),
    (GOOD_GRID + "[outputs]\ndecay_rate = { which = ['rial'] }\n", "outputs.decay_rate.which[0]"),
    (GOOD_GRID + "[outputs]\nsound_power = { fmax = 1000 }\npassby = { fmax = 2000 }\n", "outputs.passby.fmax"),
    (GOOD_GRID + "[outputs]\ncontact_force = { fmin = 500, fmax = 100 }\n", "outputs.contact_force.fmax"),
    (GOOD_GRID + GOOD_OUT + "[simulate]\nduraton = 0.1\n", "simulate.duraton"),  # unused, still checked
    (GOOD_GRID + COSIM_OUT.replace("duration = 0.02", "duration = -1.0"), "simulate.duration"),
    (GOOD_GRID + COSIM_OUT + "coupling = 'newton'\n", "simulate.coupling"),
    (GOOD_GRID + COSIM_OUT + "step = 1.0\n", "simulate.step"),
    (GOOD_GRID + COSIM_OUT.replace("'wheel'", "'bicycle'"), "simulate.vehicle"),
    ("[grid]\nvehicle.static_load = [-5.0, 7e4]\n" + COSIM_OUT, "grid.vehicle.static_load"),
    ("[grid]\nvehicle.unsprung_masss = [900.0, 950.0]\n" + COSIM_OUT, "grid.vehicle.unsprung_masss"),
    ("[base]\nroughness.levle = 3.0\n" + GOOD_GRID + COSIM_OUT, "base.roughness.levle"),
    ("[grid]\nroughness.offset_db = [0.0, 'loud']\n" + COSIM_OUT, "grid.roughness.offset_db"),
    ("[grid]\nfmu_settings.internal_stepp = [1e-4, 2e-4]\n" + COSIM_OUT, "grid.fmu_settings.internal_stepp"),
    ("[base]\nfmu_settings.internal_step = 1.0\n" + GOOD_GRID + COSIM_OUT, "base.fmu_settings.internal_step"),
    ("[base]\nfmu_settings.speed = 50.0\n" + GOOD_GRID + COSIM_OUT, "base.fmu_settings.speed"),
    ("[grid]\nroughness.offset_db = [0.0, 6.0]\n" + GOOD_OUT, "grid.roughness.offset_db"),  # no co-simulation
    ("[grid]\nfastener.stiffness = [4e7, 8e7\n" + GOOD_OUT, ""),  # not TOML
]


@pytest.mark.parametrize("text,key", BAD_STUDIES, ids=[k or "toml" for _, k in BAD_STUDIES])
def test_bad_study_files_fail_before_anything_runs_naming_the_key(tmp_path, text, key):
    path = write(tmp_path / "bad.toml", text)
    with pytest.raises(ParameterError) as info:
        sweep.load_study(path)
    message = str(info.value)
    if key:
        assert re.match(re.escape(key) + r"[:( ]", message), message
    else:
        assert message.startswith("invalid TOML in"), message
    assert message.endswith(f"[in {path}]") or not key, message


def test_the_command_line_rejects_a_bad_study_before_writing_anything(tmp_path, capsys):
    path = write(tmp_path / "bad.toml", "[grid]\nfastener.stiffness = [-1e6, 6e7]\n" + GOOD_OUT)
    out = tmp_path / "never"
    assert main(["sweep", os.fspath(path), "--out", os.fspath(out), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: grid.fastener.stiffness") and "fastener.stiffness" in err, err
    assert not out.exists()
    assert main(["sweep", os.fspath(path), "--scheduler", "tcp://127.0.0.1:1", "--workers", "2"]) == 2
    assert "--workers" in capsys.readouterr().err


def test_the_example_study_loads():
    study = sweep.load_study(ROOT / "docs" / "examples" / "study.toml")
    assert study.varied == ("fastener.stiffness", "slab.thickness", "roughness.offset_db")
    assert len(study) == 3 * 2 * 2 and study.design == "grid"
    assert set(study.outputs) == set(sweep.OUTPUTS)
    assert len({c.kernel_key for c in study.cases}) == 6  # the roughness does not change the kernel


def test_sensitivity_of_a_known_power_law():
    # y = x1^2 / x2 on a 3 x 2 grid: elasticities 2 and -1, x1 ranks first over these ranges.
    x1, x2 = np.meshgrid([1.0, 2.0, 4.0], [1.0, 3.0], indexing="ij")
    table = pd.DataFrame({"a": x1.ravel(), "b": x2.ravel(), "y": (x1 ** 2 / x2).ravel(),
                          "L_dB": 10 * np.log10(x1 ** 2 / x2).ravel(), "status": "ok"})
    sens = sweep.sensitivity(table, ["a", "b"], ["y", "L_dB"]).set_index(["output", "parameter"])
    assert sens.loc[("y", "a"), "elasticity"] == pytest.approx(2.0, rel=0.05)  # of the main-effect means
    assert sens.loc[("L_dB", "a"), "elasticity"] == pytest.approx(2.0, rel=1e-9)  # levels are powers
    assert sens.loc[("L_dB", "b"), "elasticity"] == pytest.approx(-1.0, rel=1e-9)
    assert sens.loc[("y", "a"), "rank"] == 1 and sens.loc[("y", "b"), "rank"] == 2
    assert sens.loc[("y", "a"), "importance"] + sens.loc[("y", "b"), "importance"] == pytest.approx(1.0)
