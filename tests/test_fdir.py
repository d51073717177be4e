"""FDIR: parity statistics, detection, isolation, re-fusion, fault injection and the CLI's bad specs."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from vimu.core.errors import VimuError
from vimu.core.types import ImuCalibration, ImuSamples
from vimu.datasets.imu_csv import write_imu_csv
from vimu.fusion import fdir
from vimu.fusion.array import build_array
from vimu.fusion.faults import apply_fault, inject, parse_fault
from vimu.fusion.presets import magpie_calibrations
from vimu.fusion.simulate import axes_layout, ideal_intrinsics
from vimu.main import main

RATE = 105.0


def _magpie(n: int = 5):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        calibs = [ideal_intrinsics(c) for c in magpie_calibrations(n)]
        return build_array(calibs, "centroid")


def _stacks(array, sg, sa, n, rng, turn_on=True):
    """Healthy readings of a body turning and accelerating (the array's own model) + noise + biases."""
    t = np.arange(n) / RATE
    w = 0.4 * np.sin(2 * np.pi * 0.3 * t[:, None] + np.array([0.0, 1.0, 2.0]))
    alpha = 0.4 * 2 * np.pi * 0.3 * np.cos(2 * np.pi * 0.3 * t[:, None] + np.array([0.0, 1.0, 2.0]))
    a = np.array([0.3, -0.2, 9.81]) + 0.5 * np.sin(2 * np.pi * 0.2 * t[:, None])
    N = len(array)
    R, Y = array.R_imu_virtual, array.Y.reshape(N, 3, 3)
    G = (
        np.einsum("kij,nj->nki", R, w)
        + rng.standard_normal((n, N, 3)) * sg
        + rng.normal(0, 0.01, (N, 3)) * turn_on
    )
    A = (
        np.einsum("kij,nj->nki", R, a)
        + np.einsum("kij,nj->nki", Y, alpha)
        + array.centripetal(w)
        + rng.standard_normal((n, N, 3)) * sa
        + rng.normal(0, 0.05, (N, 3))
    )
    return fdir.Stacks(np.round(t * 1e9).astype(np.int64), G, A, np.ones((n, N), bool), np.ones(N)), w


def test_parity_is_white_unit_noise_with_the_fusions_dof():
    array = _magpie()
    rng = np.random.default_rng(0)
    sg, sa = np.full((5, 3), 5e-4), np.full((5, 3), 6e-3)
    st, _ = _stacks(array, sg, sa, 20000, rng)
    for sensor, sig, dof in (("gyro", sg, 12), ("accel", sa, 10)):  # 3N−3, and 3N−3−rank(Y) = 10
        model = fdir.parity_model(array, sensor, sig)
        assert model.dof == dof
        p, ok = fdir._parity(model, array, np.ones(5, bool), st, 0, 20000, np.ones(5, bool))
        p = p - p.mean(axis=0)  # the constant biases
        cov = p.T @ p / len(p)
        np.testing.assert_allclose(np.diag(cov), 1.0, atol=0.05)
        assert np.abs(cov - np.diag(np.diag(cov))).max() < 0.05


def test_upcrossing_threshold_matches_simulated_moving_sums():
    rng = np.random.default_rng(1)
    L, d = 5, 3
    h = fdir.threshold_for_far(3600 * 105 * 2e-3, 105, L, d)  # aimed at 2e-3 upcrossings per epoch
    x = rng.chisquare(d, 400_000)
    T = np.convolve(x, np.ones(L), "valid")
    rate = np.mean((T[1:] > h) & (T[:-1] <= h))
    assert rate == pytest.approx(2e-3, rel=0.08)


def test_persistent_threshold_sets_the_latch_rate():
    """k-of-n latches of the window-mean test on independent white parity start at the target rate."""
    rng = np.random.default_rng(3)
    L, d, k, n, per_epoch = 5, 3, 3, 5, 5e-4
    h = fdir.persistent_threshold(3600 * 105 * per_epoch, 105, L, d, (k, n), "bias")
    p = rng.standard_normal((400_000, d))
    S = np.cumsum(p, axis=0)
    Tb = np.sum((S[L:] - S[:-L]) ** 2, axis=1) / L
    latched = fdir._windowed((Tb > h).astype(np.int64), n)[n:] >= k
    rate = np.mean(latched[1:] & ~latched[:-1])
    assert rate == pytest.approx(per_epoch, rel=0.15)
    # Without persistence the overlapping windows cross far more often than once per window.
    h1 = fdir.persistent_threshold(3600 * 105 * per_epoch, 105, L, d, (1, 1), "bias")
    assert np.mean((Tb[1:] > h1) & (Tb[:-1] <= h1)) == pytest.approx(per_epoch, rel=0.15)
    assert h1 > h


@pytest.mark.slow
def test_bias_step_detected_isolated_and_refused_without_it():
    array = _magpie()
    rng = np.random.default_rng(2)
    sg, sa = np.full((5, 3), 5e-4), np.full((5, 3), 6e-3)
    st, w = _stacks(array, sg, sa, int(25 * RATE), rng, turn_on=False)
    model = fdir.parity_model(array, "gyro", sg)
    bias = 5 * model.parity_sigma()[1, 2]  # 5× the per-sample parity σ on imu2's z gyro
    k0 = int(15 * RATE)
    st.gyro[k0:, 1, 2] += bias
    res = fdir.run_fdir(array, st, sg, sa)
    faults = [e for e in res.events if e.kind == "fault"]
    assert len(faults) == 1
    e = faults[0]
    assert (e.imu, e.sensor) == ("imu2", "gyro")
    assert 0 < (e.epoch - k0) / RATE <= 0.2
    assert e.loo_ratio["imu2"] < 1.0 < min(v for k, v in e.loo_ratio.items() if k != "imu2")
    assert not res.members["gyro"][e.epoch :, 1].any() and res.members["gyro"][: e.epoch].all()
    omega, _ = fdir.refuse(array, st, res.members["gyro"], res.members["accel"])
    full, _ = fdir.refuse(array, st, np.ones_like(res.members["gyro"]), res.members["accel"])
    after = slice(e.epoch + 1, None)
    # With imu2 the fused rate carries (N⁺ e_2z)·b; without it only noise.
    np.testing.assert_allclose(
        (full[after] - w[after]).mean(axis=0), array.maps().gyro[:, 5] * bias, atol=2e-5
    )
    np.testing.assert_allclose((omega[after] - w[after]).mean(axis=0), 0.0, atol=2e-5)


def test_refusion_keeps_the_output_bias_continuous_across_an_exclusion():
    # Every IMU has its own gyro bias (0.01 rad/s): the mean over four differs from that over five.
    array = _magpie()
    rng = np.random.default_rng(5)
    sg, sa = np.full((5, 3), 5e-4), np.full((5, 3), 6e-3)
    st, w = _stacks(array, sg, sa, int(25 * RATE), rng)
    k0 = int(15 * RATE)
    st.gyro[k0:, 1, 2] += 0.05
    res = fdir.run_fdir(array, st, sg, sa)
    (e,) = [e for e in res.events if e.kind == "fault"]
    full, accel = fdir.refuse(array, st, np.ones_like(res.members["gyro"]), res.members["accel"])
    plain, _ = fdir.refuse(array, st, res.members["gyro"], res.members["accel"])
    out, _, ((og, oa),) = fdir.continuous_refuse(array, st, res, full, accel, 11 + 20, int(10 * RATE))
    before, after = slice(k0 - int(5 * RATE), k0), slice(e.epoch, None)
    bias_before = (full[before] - w[before]).mean(axis=0)
    step = (plain[after] - w[after]).mean(axis=0) - bias_before
    assert np.linalg.norm(step) > 1e-3  # what the plain re-fusion hands a filter at the exclusion
    np.testing.assert_allclose((out[after] - w[after]).mean(axis=0), bias_before, atol=2e-4)
    np.testing.assert_allclose(og, step, atol=2e-4)
    np.testing.assert_allclose(out[: e.epoch], full[: e.epoch])
    assert np.allclose(oa, 0.0, atol=1e-3)


@pytest.mark.slow
def test_variance_test_catches_a_noise_burst_before_the_window_mean(monkeypatch):
    # Shorter latch-rate simulations keep this fast; the curves are cached, so clear them around it.
    monkeypatch.setattr(fdir, "LATCH_SIM_EPOCHS", 1 << 20)
    fdir.latch_rate_curve.cache_clear()
    array = _magpie()
    rng = np.random.default_rng(7)
    sg, sa = np.full((5, 3), 5e-4), np.full((5, 3), 6e-3)
    st, _ = _stacks(array, sg, sa, int(25 * RATE), rng)
    k0 = int(15 * RATE)
    st.gyro[k0:, 2, 0] += rng.standard_normal(st.gyro.shape[0] - k0) * 3 * 5e-4  # σ × √10 on imu3 gx
    try:
        plain = fdir.run_fdir(array, st, sg, sa, sensors=("gyro",))
        var = fdir.run_fdir(array, st, sg, sa, fdir.FdirConfig(tests="variance"), sensors=("gyro",))
    finally:
        fdir.latch_rate_curve.cache_clear()
    # The window mean sees the burst only by chance, late (its variance rises too): not in 0.5 s.
    assert all((p.epoch - k0) / RATE > 0.5 for p in plain.events)
    (e,) = var.events
    assert (e.imu, e.sensor, e.test) == ("imu3", "gyro", "variance")
    assert 0 < (e.epoch - k0) / RATE <= 0.5


def test_geometry_limits_isolation():
    # Two IMUs: any gyro fault of one looks exactly like the other's (mirror signatures).
    two = build_array(axes_layout(2), "centroid")
    assert np.allclose(fdir.parity_model(two, "gyro", 1.0).isolability(), 0.0, atol=1e-9)
    # A column of three: accelerometer faults across the column are indistinguishable, along it not.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        col = build_array(
            [ImuCalibration(f"imu{i}", np.eye(3), [0, 0, z]) for i, z in enumerate((-0.1, 0, 0.1))]
        )
    iso = fdir.parity_model(col, "accel", 1.0).isolability()  # column along z
    assert np.allclose(iso[:, :2], 0.0, atol=1e-6)
    assert np.all(iso[:, 2] > 0.3)


def test_minimum_detectable_bias_is_detected_at_the_stated_probability():
    array = _magpie()
    sg = np.full((5, 3), 5e-4)
    model = fdir.parity_model(array, "gyro", sg)
    th = fdir.Thresholds.make(1.0, RATE, 11, model.dof, "chi2")
    mdb = fdir.minimum_detectable_bias(model, th, 0.99, "chi2")
    lam = 11 * (mdb[0, 0] / model.parity_sigma()[0, 0]) ** 2
    rng = np.random.default_rng(3)
    T = rng.noncentral_chisquare(11 * model.dof, lam, 20000)
    assert np.mean(T > th.full) == pytest.approx(0.99, abs=0.005)


def _imu(n=1000):
    t = np.arange(n, dtype=np.int64) * 10_000_000
    g = np.tile([0.1, -0.2, 0.3], (n, 1))
    a = np.tile([0.0, 0.0, 9.81], (n, 1))
    return ImuSamples(t, g, a, "imu3", "imu3")


@pytest.mark.parametrize(
    ("spec", "check"),
    [
        (
            "imu3:bias:gx:0.05@2",
            lambda s: np.allclose(s.gyro[200:, 0], 0.15) and np.allclose(s.gyro[:200, 0], 0.1),
        ),
        (
            "imu3:ramp:az:0.5@2-4",
            lambda s: np.isclose(s.accel[399, 2], 9.81 + 0.5 * 1.99) and s.accel[400, 2] == 9.81,
        ),
        ("imu3:stuck:gyro:0@5", lambda s: np.allclose(s.gyro[500:], [0.1, -0.2, 0.3])),
        ("imu3:scale:gz:0.1@0", lambda s: np.allclose(s.gyro[:, 2], 0.33)),
        ("imu3:saturation:az:9@1", lambda s: np.allclose(s.accel[100:, 2], 9.0) and s.accel[99, 2] == 9.81),
        ("imu3:dropout:all:0@2-3", lambda s: len(s) == 900 and not np.any((s.t_ns >= 2e9) & (s.t_ns < 3e9))),
        ("imu3:noise:ax:0.2@0", lambda s: abs(s.accel[:, 0].std() - 0.2) < 0.02),
        ("imu3:spikes:gy:1@0", lambda s: 5 <= np.sum(np.abs(s.gyro[:, 1] + 0.2) > 0.5) <= 40),
    ],
)
def test_fault_kinds(spec, check):
    out, truth = apply_fault(_imu(), parse_fault(spec), 0, seed=1)
    assert check(out)
    assert truth["spec"] == spec and truth["start_ns"] == int(float(spec.split("@")[1].split("-")[0]) * 1e9)


@pytest.mark.parametrize(
    ("spec", "field"),
    [
        ("imu3:bias:gq:0.05@2", "CHANNELS"),
        ("imu3:wobble:gx:0.05@2", "KIND"),
        ("imu3:bias:gx:big@2", "MAGNITUDE"),
        ("imu3:bias:gx:0.05@x", "START"),
        ("imu3:bias:gx:0.05@5-4", "END"),
        ("imu3:bias:gx", "spec"),
    ],
)
def test_bad_fault_specs_name_the_field(spec, field):
    with pytest.raises(VimuError) as err:
        parse_fault(spec)
    assert err.value.field == field


def test_unknown_imu_and_start_past_the_end():
    s = {"imu3": _imu()}
    with pytest.raises(VimuError) as err:
        inject(s, [parse_fault("imu9:bias:gx:0.05@2")])
    assert err.value.field == "IMU"
    with pytest.raises(VimuError) as err:
        inject(s, [parse_fault("imu3:bias:gx:0.05@20")])
    assert err.value.field == "START"


def test_cli_bad_specs_exit_2_naming_the_field(tmp_path, capsys):
    write_imu_csv(tmp_path / "imu3.csv", _imu())
    for spec, field in (
        ("imu9:bias:gx:0.05@2", "IMU"),
        ("imu3:bias:gw:0.05@2", "CHANNELS"),
        ("imu3:bias:gx:0.05@99", "START"),
    ):
        code = main(["inject", "--fault", spec, str(tmp_path / "imu3.csv"), "--out", str(tmp_path / "o.csv")])
        assert code == 2
        assert f"field '{field}'" in capsys.readouterr().err
    code = main(
        [
            "simulate",
            "--n",
            "3",
            "--duration",
            "5",
            "--fault",
            "imu4:bias:gx:0.05@2",
            "--out",
            str(tmp_path / "sim"),
        ]
    )
    assert code == 2 and "field 'IMU'" in capsys.readouterr().err
    assert not (tmp_path / "sim").exists()


@pytest.mark.slow
def test_cli_inject_then_fdir_finds_it(tmp_path, capsys):
    sim = tmp_path / "sim"
    assert (
        main(
            [
                "simulate",
                "--layout",
                "magpie",
                "--intrinsics",
                "ideal",
                "--duration",
                "20",
                "--rate",
                "105",
                "--motion",
                "twist",
                "--fault",
                "imu4:bias:gz:0.01@8",
                "--out",
                str(sim),
            ]
        )
        == 0
    )
    out = tmp_path / "fd"
    assert (
        main(
            [
                "fdir",
                "--calib",
                str(sim / "kalibr_imu_chain.yaml"),
                "--fdir-noise",
                "calibration",
                "--truth",
                str(sim / "faults.json"),
                "--out",
                str(out),
                *sorted(map(str, sim.glob("imu*.csv"))),
            ]
        )
        == 0
    )
    import json

    doc = json.loads((out / "fdir.json").read_text())
    assert doc["scores"][0]["detected"] and doc["scores"][0]["correct"]
    assert doc["scores"][0]["delay_s"] < 0.5
    assert (out / "fdir.png").stat().st_size > 10_000
    ev = tmp_path / "events.json"
    assert (
        main(
            [
                "fuse",
                "--fdir",
                "--fdir-noise",
                "calibration",
                "--events",
                str(ev),
                "--calib",
                str(sim / "kalibr_imu_chain.yaml"),
                "--out",
                str(tmp_path / "v.csv"),
                *sorted(map(str, sim.glob("imu*.csv"))),
            ]
        )
        == 0
    )
    events = json.loads(ev.read_text())
    assert [(e["imu"], e["sensor"], e["kind"]) for e in events] == [("imu4", "gyro", "fault")]
    assert set(events[0]) >= {"t_ns", "imu", "sensor", "kind", "statistic", "threshold"}


@pytest.mark.slow
def test_virtual_source_with_fdir_drops_the_imu_and_switches_noise():
    from vimu.core.sequence import Sequence
    from vimu.fusion import simulate as sim
    from vimu.fusion.motion import ConstantTwist
    from vimu.vio.imu_source import parse_source

    calibs = [ideal_intrinsics(c) for c in magpie_calibrations(5)]
    res = sim.simulate_array(
        ConstantTwist([0.05, 0.0, 0.3], [0.5, 0, 0]), calibs, "mems", 20, 105, seed=4, truth_rate_hz=0
    )
    imus, _ = inject(res.imus, [parse_fault("imu2:bias:gz:0.05@12")])
    seq = Sequence(imus=imus, calibrations=res.calibrations)
    spec = parse_source({"virtual": {"imus": [f"imu{k}" for k in range(1, 6)], "fdir": True}}, "test")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        src = spec.build(seq, "calibration")
    events = src.details["fdir"]["events"]
    assert [(e["imu"], e["sensor"], e["kind"]) for e in events] == [("imu2", "gyro", "fault")]
    t_event = events[0]["t_ns"]
    assert 0 < (t_event - int(imus["imu2"].t_ns[0])) * 1e-9 - 12 < 0.5
    assert len(src.noise_schedule) == 1 and src.noise_schedule[0][0] == t_event
    # four IMUs instead of five: the gyro density grows by √(5/4), the accelerometer's is unchanged.
    assert src.noise_schedule[0][1].gyro_white / src.noise.gyro_white == pytest.approx(
        np.sqrt(5 / 4), rel=0.02
    )
    assert src.noise_schedule[0][1].accel_white == pytest.approx(src.noise.accel_white)
    assert spec.to_config()["virtual"]["fdir"] is True
