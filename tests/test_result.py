"""The Result contract: shapes, NaN policy, atomic save/load round trip, and the frames."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

from tetherlab.frames import (
    euler_angles,
    geometric_frame,
    material_frame,
    project_loads,
    tangent_from_angles,
    to_geometric_frame,
)
from tetherlab.result import (
    LOAD_FIELDS,
    Result,
    ResultFileError,
    ResultRecorder,
    RunStats,
    load_result,
    waterline_crossing,
)


def _make_result(nt: int = 4, ns: int = 5, not_modelled: list[str] | None = None) -> Result:
    rng = np.random.default_rng(0)
    sigma = np.linspace(0.0, 1.0, ns)
    rec = ResultRecorder(sigma)
    for k in range(nt):
        s = np.linspace(0.0, 10.0 + k, 11)
        pos = np.stack([np.zeros_like(s), s, s - 5.0], axis=1)
        loads = {name: rng.normal(size=s.size) for name in LOAD_FIELDS if name not in (not_modelled or [])}
        rec.record(0.5 * k, 10.0 + k, s, pos, loads, twist=np.linspace(0, 0.1 * k, s.size))
    return rec.build({"method": "test", "not_modelled": not_modelled or []})


def test_shapes_and_wrong_shape_rejected() -> None:
    res = _make_result()
    assert res.position.shape == (4, 5, 3)
    assert res.tension.shape == (4, 5)
    with pytest.raises(ValueError, match="tension"):
        Result(
            time=res.time, length=res.length, wet_length=res.wet_length, entry_angle=res.entry_angle,
            sigma=res.sigma, position=res.position, tension=res.tension[:, :3],
            shear_normal=res.shear_normal, shear_binormal=res.shear_binormal,
            moment_torsion=res.moment_torsion, moment_normal=res.moment_normal,
            moment_binormal=res.moment_binormal, twist=res.twist,
        )


def test_unmodelled_fields_are_nan_and_listed() -> None:
    res = _make_result(not_modelled=["shear_normal", "moment_torsion"])
    assert set(res.not_modelled) >= {"shear_normal", "moment_torsion"}
    assert np.all(np.isnan(res.shear_normal))
    res.check_finite()  # NaN only where listed: fine


def test_nan_in_a_modelled_field_is_an_error() -> None:
    res = _make_result()
    res.tension[2, 1] = np.nan
    with pytest.raises(ValueError, match=r"tension is not finite at t = 1 s"):
        res.check_finite()


def test_save_load_round_trip_is_atomic(tmp_path) -> None:
    res = _make_result()
    path = res.save(tmp_path / "sub" / "r.npz")
    assert [p.name for p in path.parent.iterdir()] == ["r.npz"]  # no temp file left
    back = load_result(path)
    for name in ("time", "length", "sigma", "position", "tension", "twist"):
        np.testing.assert_array_equal(getattr(back, name), getattr(res, name))
    assert back.meta["method"] == "test"


def test_failed_save_leaves_nothing(tmp_path, monkeypatch) -> None:
    res = _make_result()

    def boom(*a, **k):
        raise OSError("disk full")

    monkeypatch.setattr(np, "savez_compressed", boom)
    with pytest.raises(OSError):
        res.save(tmp_path / "r.npz")
    assert os.listdir(tmp_path) == []


def test_load_rejects_foreign_npz(tmp_path) -> None:
    np.savez(tmp_path / "x.npz", a=np.zeros(3))
    with pytest.raises(ValueError, match=r"x\.npz: not a tetherlab Result"):
        load_result(tmp_path / "x.npz")


def test_meta_is_json(tmp_path) -> None:
    res = _make_result()
    res.meta["step_stats"] = {"iterations": np.arange(3), "nan": float("nan")}
    path = res.save(tmp_path / "r.npz")
    with np.load(path) as data:
        meta = json.loads(str(data["meta"]))
    assert meta["step_stats"]["iterations"] == [0, 1, 2]
    assert meta["step_stats"]["nan"] is None


def test_waterline_crossing_linear_interpolation() -> None:
    s = np.array([0.0, 1.0, 2.0, 3.0])
    pos = np.array([[0, 0, -2.0], [0, 1, -1.0], [0, 2, 1.0], [0, 3, 2.0]])
    wet, angle = waterline_crossing(s, pos)
    assert wet == pytest.approx(1.5)
    assert angle == pytest.approx(np.arctan2(2.0, 1.0))


def test_wet_length_is_length_in_water_whichever_end_is_wet() -> None:
    s = np.array([0.0, 1.0, 2.0, 3.0])
    pos = np.array([[0, 0, 2.0], [0, 1, 1.0], [0, 2, -1.0], [0, 3, -2.0]])  # lower end in air
    wet, angle = waterline_crossing(s, pos)
    assert wet == pytest.approx(1.5)
    assert angle == pytest.approx(-np.arctan2(2.0, 1.0))


def test_frames_orthonormal_and_right_handed() -> None:
    rng = np.random.default_rng(1)
    theta = rng.uniform(-np.pi, np.pi, 50)
    phi = rng.uniform(-1.4, 1.4, 50)
    gamma = rng.uniform(-np.pi, np.pi, 50)
    t = tangent_from_angles(theta, phi)
    th2, ph2 = euler_angles(t)
    np.testing.assert_allclose(th2, theta, atol=1e-12)
    np.testing.assert_allclose(ph2, phi, atol=1e-12)
    n, b = material_frame(t, gamma)
    np.testing.assert_allclose(np.sum(n * t, axis=1), 0.0, atol=1e-12)
    np.testing.assert_allclose(np.sum(n * b, axis=1), 0.0, atol=1e-12)
    np.testing.assert_allclose(np.cross(t, n), b, atol=1e-12)  # t × n = b
    n0, _ = geometric_frame(t)
    assert np.all(n0[:, 2] >= 0.0)  # the zero-twist normal points "up"


def test_projection_under_twist_exchanges_shears() -> None:
    """Physics.md §7.2 B: under roll, S_n → S_n0 cos γ and S_b → −S_n0 sin γ."""
    t = tangent_from_angles(0.0, 0.3)
    n0, b0 = geometric_frame(t)
    F = 50.0 * t + 10.0 * n0
    for gamma in (0.0, 0.4, np.pi / 2):
        loads = project_loads(F, np.zeros(3), t, gamma)
        assert loads["tension"] == pytest.approx(50.0)
        assert loads["shear_normal"] == pytest.approx(10.0 * np.cos(gamma))
        assert loads["shear_binormal"] == pytest.approx(-10.0 * np.sin(gamma))
        # and back to the zero-twist frame (docs/results.md): the shear is S_n0 = 10 N again
        sn0, sb0 = to_geometric_frame(loads["shear_normal"], loads["shear_binormal"], gamma)
        assert sn0 == pytest.approx(10.0) and sb0 == pytest.approx(0.0, abs=1e-12)


# ---------------------------------------------------------------------------------------
# run statistics (SPEC §2) and unreadable files (#11)
# ---------------------------------------------------------------------------------------


def test_run_stats_round_trip(tmp_path) -> None:
    st = RunStats(dt=2.5e-4, dt_rule="stability: 0.5·Δs/c", time_steps=400, nonlinear_iterations=0,
                  function_evaluations=1600, nodes_inserted=3, setup_wall_time=0.25, warnings=["capped"])
    assert RunStats.from_dict(st.to_dict()) == st
    res = _make_result()
    res.stats = st
    back = load_result(res.save(tmp_path / "r.npz"))
    assert back.stats == st
    assert "stats" not in back.meta
    # a Result without statistics reads back without them
    assert load_result(_make_result().save(tmp_path / "n.npz")).stats is None
    assert RunStats(dt=0.1, dt_rule="x").warnings == []


@pytest.mark.parametrize(
    "bad, match",
    [
        ({"dt_rule": "x"}, "lack"),
        ({"dt": 0.1, "dt_rule": "x", "steps": 3}, "unknown"),
        ({"dt": "fast", "dt_rule": "x"}, "dt"),
        ({"dt": 0.1, "dt_rule": "x", "time_steps": 2.5}, "time_steps"),
        ({"dt": 0.1, "dt_rule": "x", "warnings": "one"}, "warnings"),
    ],
)
def test_run_stats_from_bad_dict(bad, match) -> None:
    with pytest.raises(ValueError, match=match):
        RunStats.from_dict(bad)


def _saved(tmp_path) -> "os.PathLike[str]":
    return _make_result().save(tmp_path / "good.npz")


def _with_meta(tmp_path, meta_text: str):
    good = _saved(tmp_path)
    with np.load(good) as data:
        arrays = {k: data[k] for k in data.files}
    arrays["meta"] = np.array(meta_text)
    path = tmp_path / "m.npz"
    np.savez(path, **arrays)
    return path


def test_load_result_truncated(tmp_path) -> None:
    good = _saved(tmp_path)
    raw = good.read_bytes()
    bad = tmp_path / "trunc.npz"
    bad.write_bytes(raw[: len(raw) // 2])
    with pytest.raises(ResultFileError, match=r"trunc\.npz: .*truncated"):
        load_result(bad)


def test_load_result_empty(tmp_path) -> None:
    bad = tmp_path / "empty.npz"
    bad.write_bytes(b"")
    with pytest.raises(ResultFileError, match=r"empty\.npz: .*empty"):
        load_result(bad)


def test_load_result_text(tmp_path) -> None:
    bad = tmp_path / "text.npz"
    bad.write_text("time,tension\n0,1\n", encoding="utf-8")
    with pytest.raises(ResultFileError, match=r"text\.npz: .*not an \.npz"):
        load_result(bad)


def test_load_result_corrupted_member(tmp_path) -> None:
    good = _saved(tmp_path)
    raw = bytearray(good.read_bytes())
    # flip bytes inside the compressed data of the first member, keep the archive directory
    for i in range(60, 200):
        raw[i] ^= 0xFF
    bad = tmp_path / "corrupt.npz"
    bad.write_bytes(bytes(raw))
    with pytest.raises(ResultFileError, match=r"corrupt\.npz: .*corrupted"):
        load_result(bad)


def test_load_result_missing_file_and_directory(tmp_path) -> None:
    with pytest.raises(ResultFileError, match=r"nothere\.npz: .*cannot be read"):
        load_result(tmp_path / "nothere.npz")
    (tmp_path / "d.npz").mkdir()
    with pytest.raises(ResultFileError, match="directory"):
        load_result(tmp_path / "d.npz")


@pytest.mark.parametrize(
    "meta_text, match",
    [
        ("{bad json", "not valid JSON"),
        ("[1, 2]", "JSON list"),
        ('{"stats": {"dt": "x", "dt_rule": "r"}}', "meta stats"),
    ],
)
def test_load_result_bad_meta(tmp_path, meta_text, match) -> None:
    with pytest.raises(ResultFileError, match=match) as info:
        load_result(_with_meta(tmp_path, meta_text))
    assert "m.npz" in str(info.value)


def test_load_result_meta_not_a_string(tmp_path) -> None:
    good = _saved(tmp_path)
    with np.load(good) as data:
        arrays = {k: data[k] for k in data.files}
    arrays["meta"] = np.arange(3)
    np.savez(tmp_path / "m.npz", **arrays)
    with pytest.raises(ResultFileError, match="JSON string"):
        load_result(tmp_path / "m.npz")


def test_result_file_error_is_a_value_error() -> None:
    assert issubclass(ResultFileError, ValueError)


# ---------------------------------------------------------------------------------------
# the vehicle series (#12)
# ---------------------------------------------------------------------------------------


def test_vehicle_series_default_to_absent_and_round_trip(tmp_path) -> None:
    from tetherlab.result import VEHICLE_FIELDS

    res = _make_result()
    for name in VEHICLE_FIELDS:
        assert getattr(res, name).shape == (4, 3) and np.all(np.isnan(getattr(res, name)))
    assert not res.has_vehicle_series()
    res.check_finite()  # absent is fine
    res.vehicle_position = np.arange(12.0).reshape(4, 3)
    res.vehicle_velocity = np.ones((4, 3))
    res.tether_force_on_vehicle = np.full((4, 3), 2.0)
    assert res.has_vehicle_series()
    back = load_result(res.save(tmp_path / "r.npz"))
    np.testing.assert_array_equal(back.vehicle_position, res.vehicle_position)
    np.testing.assert_array_equal(back.tether_force_on_vehicle, res.tether_force_on_vehicle)
    assert np.all(np.isnan(back.thrust))


def test_old_files_without_vehicle_series_load(tmp_path) -> None:
    from tetherlab.result import VEHICLE_FIELDS

    arrays = _make_result().to_arrays()
    for name in VEHICLE_FIELDS:
        del arrays[name]
    path = tmp_path / "old.npz"
    np.savez_compressed(path, **arrays)
    back = load_result(path)
    assert back.vehicle_position.shape == (4, 3) and np.all(np.isnan(back.vehicle_position))


def test_vehicle_series_shape_and_partial_nan_refused() -> None:
    res = _make_result()
    arrays = {k: getattr(res, k) for k in ("time", "length", "wet_length", "entry_angle", "sigma", "position",
                                           *LOAD_FIELDS, "twist")}
    with pytest.raises(ValueError, match=r"vehicle_velocity has shape \(4,\), expected \(4, 3\)"):
        Result(**arrays, vehicle_velocity=np.zeros(4))
    res.vehicle_position = np.zeros((4, 3))
    res.vehicle_position[2, 1] = np.nan
    with pytest.raises(ValueError, match="vehicle_position is not finite at t = 1 s"):
        res.check_finite()


def test_recorder_carries_the_vehicle_series() -> None:
    rec = ResultRecorder(np.linspace(0.0, 1.0, 3))
    s = np.linspace(0.0, 2.0, 3)
    pos = np.stack([np.zeros(3), s, s - 1.0], axis=1)
    for k in range(2):
        veh = {"vehicle_position": [0.0, k, -1.0], "vehicle_velocity": [0.0, 1.0, 0.0], "thrust": [1.0, 2.0, 3.0],
               "tether_force_on_vehicle": [0.0, 5.0, 5.0]}
        rec.record(float(k), 2.0, s, pos, {"tension": np.ones(3)}, vehicle=veh)
    res = rec.build({"method": "test"})
    assert res.vehicle_position[1].tolist() == [0.0, 1.0, -1.0] and res.thrust[0].tolist() == [1.0, 2.0, 3.0]


def test_lower_end_force_is_the_internal_force_at_the_vehicle() -> None:
    """T t + S_n n + S_b b at σ = 0 with the tangent of the Result's shape (a straight cable at 30°)."""
    from tetherlab.result import lower_end_force

    rec = ResultRecorder(np.linspace(0.0, 1.0, 5))
    s = np.linspace(0.0, 10.0, 11)
    c, sn = np.cos(np.radians(30.0)), np.sin(np.radians(30.0))
    pos = np.stack([np.zeros_like(s), c * s, sn * s], axis=1)
    loads = {"tension": np.full(11, 100.0), "shear_normal": np.full(11, -10.0), "shear_binormal": np.full(11, 4.0)}
    rec.record(0.0, 10.0, s, pos, loads)
    rec.record(1.0, 10.0, s, pos, {"tension": np.full(11, 50.0)})  # shears not modelled: count as 0
    F = lower_end_force(rec.build({"method": "test"}))
    t = np.array([0.0, c, sn])
    n = np.array([0.0, -sn, c])  # n0 = b0 × t with b0 = t × z / |t × z| = +x
    b = np.array([1.0, 0.0, 0.0])
    np.testing.assert_allclose(F[0], 100.0 * t - 10.0 * n + 4.0 * b, atol=1e-12)
    np.testing.assert_allclose(F[1], 50.0 * t, atol=1e-12)
