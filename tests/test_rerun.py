"""tetherlab.rerun_log: the .rrd round trip (read back with rerun.chunk.RrdReader), the
`rerun rrd verify` check and `tetherlab run --rrd`."""

from __future__ import annotations

import shutil
import subprocess
import sys
import types
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest
from rerun.chunk import RrdReader

from tetherlab import cli, solvers
from tetherlab.reference import TANK_OBSERVATION_POINTS
from tetherlab.rerun_log import (
    SCALAR_QUANTITIES,
    entity_label,
    location_label,
    write_recording,
)
from tetherlab.result import ResultRecorder
from tetherlab.scenario import load_scenario

SCENARIOS = Path(__file__).resolve().parents[1] / "comparisons" / "scenarios"
#: logged values are float64 and must come back bit-exact up to arithmetic in at_arc_length
VALUE_TOL = 1e-12


def _standin_result(scenario, label: str, factor: float):
    """A Result with the scenario's static closed form, tension × factor × (1 + 0.01 t)."""
    from tetherlab.reference import reference_for

    ref = reference_for(scenario)
    rec = ResultRecorder(scenario.sigma())
    s = np.linspace(0.0, ref.length, 201)
    for t in scenario.output_times():
        rec.record(float(t), ref.length, s, ref.position(s), {"tension": ref.tension(s) * factor * (1 + 0.01 * t)})
    return rec.build({"method": label, "scenario": scenario.name})


def _read(path: Path) -> dict[str, list]:
    chunks = defaultdict(list)
    for ch in RrdReader(str(path)).store().stream().to_chunks():
        chunks[ch.entity_path].append(ch)
    return chunks


def _rows(chunks) -> int:
    return sum(ch.num_rows for ch in chunks if not ch.is_static)


def test_rrd_round_trip_tank(tmp_path):
    sc = load_scenario(SCENARIOS / "tank_pinned.toml")
    a = _standin_result(sc, "alpha", 1.0)
    b = _standin_result(sc, "beta", 1.1)
    b.meta["variant"] = "published"  # label beta[published] -> entity beta_published
    path = write_recording([a, b], sc, tmp_path / "tank.rrd")
    assert path.is_file() and not list(tmp_path.glob("*.tmp"))
    chunks = _read(path)
    nt = a.time.size
    labels = ["alpha", "beta_published"]
    assert entity_label(b.method) == "beta_published"
    for lab in labels:
        assert _rows(chunks[f"/cable/{lab}"]) == nt
        for loc in ["lower_end", "winch"] + [location_label(s) for s in TANK_OBSERVATION_POINTS]:
            assert _rows(chunks[f"/loads/tension/{loc}/{lab}"]) == nt, loc
            assert _rows(chunks[f"/loads/force_magnitude/{loc}/{lab}"]) == nt, loc
        # quantities the Result does not model are not logged (never zeros)
        assert f"/loads/shear_normal/winch/{lab}" not in chunks
    for static in ("/environment/water_surface", "/environment/pool_floor", "/winch", "/legend/tension_scale", "/legend/note"):
        assert static in chunks and all(ch.is_static for ch in chunks[static]), static
    assert "/rov" not in chunks  # free lower end: no vehicle
    # one logged value against the Result: tension at 1.40 m from the free end, middle output time
    k = nt // 2
    (ch,) = [c for c in chunks[f"/loads/tension/{location_label(1.40)}/beta_published"] if not c.is_static]
    batch = ch.to_record_batch()
    times = np.array(batch.column("sim_time").cast("int64").to_numpy()) * 1e-9
    vals = np.array([v[0] for v in batch.column("Scalars:scalars").to_pylist()])
    j = int(np.argmin(np.abs(times - b.time[k])))
    assert times[j] == pytest.approx(b.time[k], abs=1e-9)
    assert vals[j] == pytest.approx(b.at_arc_length("tension", 1.40)[k], abs=VALUE_TOL)
    # the cable strip: ns − 1 coloured segments per frame, end points = Result nodes
    (cc,) = [c for c in chunks["/cable/alpha"] if not c.is_static]
    strips = cc.to_record_batch().column("LineStrips3D:strips").to_pylist()
    assert len(strips[k]) == a.sigma.size - 1
    assert np.allclose(np.array(strips[k][0][0]), a.position[k, 0]) and np.allclose(np.array(strips[k][-1][-1]), a.position[k, -1])


def test_rrd_vehicle_scenario_and_verify(tmp_path):
    sc = load_scenario(SCENARIOS / "catenary_two_media.toml")
    res = _standin_result(sc, "alpha", 1.0)
    path = write_recording([res], sc, tmp_path / "cat")
    assert path.suffix == ".rrd"
    chunks = _read(path)
    assert _rows(chunks["/rov"]) == res.time.size and "/rov/body" in chunks
    assert not any(p.startswith("/loads/tension/s") for p in chunks)  # no observation points for a vehicle
    exe = shutil.which("rerun") or str(Path(sys.executable).with_name("rerun"))
    assert Path(exe).exists(), "the rerun CLI (installed with rerun-sdk) is missing"
    proc = subprocess.run([exe, "rrd", "verify", str(path)], check=False, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr


def test_cli_run_writes_rrd_and_figures(tmp_path, monkeypatch, capsys):
    sc = load_scenario(SCENARIOS / "catenary_two_media.toml")
    mod = types.ModuleType("tetherlab_test_rrd_standin")
    mod.VARIANTS = ("default",)
    mod.solve = lambda scenario, *, variant=None, options=None, progress=False: _standin_result(scenario, "standin", 1.0)
    monkeypatch.setitem(sys.modules, "tetherlab_test_rrd_standin", mod)
    monkeypatch.setitem(solvers.METHODS, "standin", "tetherlab_test_rrd_standin")
    rrd = tmp_path / "run.rrd"
    status = cli.main(["run", str(SCENARIOS / "catenary_two_media.toml"), "--method", "standin", "--out",
                       str(tmp_path / "r.npz"), "--rrd", str(rrd), "--figures", "-q"])
    assert status == 0
    out = capsys.readouterr().out
    assert f"rerun recording written to {rrd}" in out and out.count("figure written to") == 2
    chunks = _read(rrd)
    assert _rows(chunks["/cable/standin"]) == sc.output_times().size
    assert set(SCALAR_QUANTITIES) >= {"tension", "force_magnitude"}
