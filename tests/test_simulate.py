"""The multi-IMU simulator against known truth: kinematics, noise levels, bias processes, seeds,
timing, presets against their source files, and the ``vimu simulate`` folder."""

from __future__ import annotations

import csv
from dataclasses import replace

import numpy as np
import pytest
from rigid import strapdown_rk4
from scipy.spatial.transform import Rotation

from vimu.core.constants import GRAVITY_WORLD
from vimu.core.errors import VimuError
from vimu.core.types import ImuCalibration
from vimu.fusion import simulate as sim
from vimu.fusion.motion import Static, ground_robot, hallway_loop, handheld
from vimu.fusion.presets import MAGPIE_ALLAN, PRESETS, SensorNoise, get_preset, magpie_calibrations
from vimu.main import main


def _white_walk(white: float, walk: float, **kw) -> sim.ImuPreset:
    base = get_preset("mems")
    return replace(
        base,
        name="test",
        gyro=SensorNoise(white=white, walk=walk, **kw),
        accel=SensorNoise(white=10 * white, walk=10 * walk, **kw),
    )


# --- kinematics: noise-free readings are exact derivatives of the truth -------------------------


def test_static_specific_force_reads_plus_g_on_up_axis():
    R = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])  # body x points down
    res = sim.simulate_array(Static(R_world_body=R), "axes", "mems", 1.0, 100.0, 0, n_imus=2, noise=False)
    for samples in res.imus.values():
        np.testing.assert_allclose(samples.accel, np.tile([-9.81, 0.0, 0.0], (len(samples), 1)), atol=1e-12)
        np.testing.assert_allclose(samples.gyro, 0.0, atol=1e-15)


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["ground", "handheld"])
def test_integrating_noise_free_imu_reproduces_truth_within_1mm_over_60s(kind):
    loop = hallway_loop()
    if kind == "ground":
        motion = ground_robot(loop, speed=None, duration_s=62.0)
    else:
        xyz = np.column_stack([loop, 1.3 + 0.08 * np.sin(np.arange(len(loop)) * 1.1)])
        motion = handheld(xyz, speed=None, duration_s=62.0)
    body = [ImuCalibration("imu1", np.eye(3), np.zeros(3))]
    res = sim.simulate_array(motion, body, "mems", 60.0, 200.0, seed=0, noise=False, truth_rate_hz=200.0)
    s = res.imus["imu1"]
    truth = res.truth
    np.testing.assert_array_equal(truth.t_ns, s.t_ns)
    t_s = (s.t_ns - s.t_ns[0]) * 1e-9
    p = strapdown_rk4(s.gyro, s.accel, t_s, truth.R_world_body[0], truth.v_world[0], truth.p_world_body[0])
    err = np.linalg.norm(p - truth.p_world_body[::2], axis=1)
    travelled = np.sum(np.linalg.norm(np.diff(truth.p_world_body, axis=0), axis=1))
    assert travelled > 25.0  # a real drive, not a robot standing still
    assert err.max() < 1e-3, f"max position error {err.max():.2e} m"


def test_lever_arm_and_rotation_match_the_imu_point_trajectory():
    """An offset, rotated IMU reads R_imu_world (d²/dt² (p + R r) − g): checks α×r and ω×(ω×r)."""
    loop = hallway_loop()
    motion = handheld(np.column_stack([loop, 1.3 + 0.1 * np.cos(np.arange(len(loop)))]), speed=1.0)
    R_imu_body = Rotation.from_rotvec([0.4, -1.1, 0.7]).as_matrix()
    r = np.array([0.12, -0.3, 0.25])
    calib = ImuCalibration("imu1", R_imu_body, r)
    res = sim.simulate_array(motion, [calib], "mems", 30.0, 50.0, seed=0, noise=False)
    s = res.imus["imu1"]
    h = 1e-3
    t = (s.t_ns - motion.t0_ns) * 1e-9

    def point(tt):
        st = motion.state_s(tt)
        return st.p_world_body + np.einsum("nij,j->ni", st.R_world_body, r), st

    (pp, _), (p0, st), (pm, _) = point(t + h), point(t), point(t - h)
    a_point = (pp - 2 * p0 + pm) / h**2
    expected = np.einsum("ij,nkj,nk->ni", R_imu_body, st.R_world_body, a_point - GRAVITY_WORLD)
    lever = np.cross(st.alpha_body, r) + np.cross(st.omega_body, np.cross(st.omega_body, r))
    assert np.abs(lever).max() > 0.05  # the lever-arm terms are large enough to matter here
    np.testing.assert_allclose(s.accel, expected, atol=2e-5)
    np.testing.assert_allclose(s.gyro, st.omega_body @ R_imu_body.T, atol=1e-12)


def test_magpie_intrinsics_invert_through_the_correction_module():
    from vimu.fusion.correction import correct

    motion = ground_robot(hallway_loop(), speed=0.8)
    calibs = magpie_calibrations(5)
    res = sim.simulate_array(motion, calibs, "mems", 20.0, 105.0, seed=0, noise=False)
    for c in calibs:
        raw = res.imus[c.name]
        # gyro_M ≈ 0.87: the raw gyro reads ~13 % low, as on the real rig.
        t_body = res.sample_times_ns[c.name]
        st = motion.state(t_body)
        true_w = st.omega_body @ c.R_imu_body.T
        turning = np.linalg.norm(true_w, axis=1) > 0.2
        ratio = np.linalg.norm(raw.gyro[turning], axis=1) / np.linalg.norm(true_w[turning], axis=1)
        assert 0.85 < np.median(ratio) < 0.89
        fixed = correct(raw, c)
        np.testing.assert_allclose(fixed.gyro, true_w, atol=1e-12)
        r = c.p_body_imu
        f_imu = (
            st.specific_force_body()
            + np.cross(st.alpha_body, r)
            + np.cross(st.omega_body, np.cross(st.omega_body, r))
        )
        np.testing.assert_allclose(fixed.accel, f_imu @ c.R_imu_body.T, atol=1e-12)
        # Kalibr's sign: t_body = t_imu + time_offset.
        np.testing.assert_array_equal(t_body - raw.t_ns, round(c.time_offset_s * 1e9))


# --- noise processes ------------------------------------------------------------------------------


@pytest.mark.parametrize("preset", ["mems", "tactical"])
def test_white_noise_std_matches_density(preset):
    p = get_preset(preset).white_and_walk()
    rate = 200.0
    res = sim.simulate_array(Static(), "axes", p, 500.0, rate, seed=3, n_imus=1, keep_biases=True)
    s = res.imus["imu1"]
    gb, ab = res.biases["imu1"]
    g_noise = s.gyro - gb
    a_noise = s.accel - ab - np.array([0.0, 0.0, 9.81])
    np.testing.assert_allclose(g_noise.std(0), p.gyro.white * np.sqrt(rate), rtol=0.03)
    np.testing.assert_allclose(a_noise.std(0), p.accel.white * np.sqrt(rate), rtol=0.03)


@pytest.mark.slow
def test_bias_random_walk_variance_grows_as_K2_t():
    K, rate = 2e-4, 10.0
    p = _white_walk(1e-4, K)
    n_imus = 200  # 600 independent gyro walks
    res = sim.simulate_array(
        Static(), "axes", p, 400.0, rate, seed=11, n_imus=n_imus, keep_biases=True, truth_rate_hz=0
    )
    walks = np.stack([res.biases[f"imu{i + 1}"][0] for i in range(n_imus)])  # (N, n, 3)
    walks = walks.transpose(1, 0, 2).reshape(walks.shape[1], -1)  # (n, 600)
    assert np.all(walks[0] == 0.0)  # no turn-on bias in this preset: the walk starts at 0
    for t in (50.0, 200.0, 400.0):
        var = np.mean(walks[int(t * rate)] ** 2)
        assert var == pytest.approx(K**2 * t, rel=0.2)  # 600 samples: 5.8 % σ on a variance
    # Increments of one long walk: Var(b(t+Δ) − b(t)) = K²Δ, from 10⁴ independent increments per axis.
    long = sim.simulate_array(
        Static(), "axes", p, 1e5, rate, seed=12, n_imus=1, keep_biases=True, truth_rate_hz=0
    )
    b = long.biases["imu1"][0]
    inc = b[100::100] - b[:-100:100]
    np.testing.assert_allclose(inc.var(0), K**2 * 10.0, rtol=0.05)


def test_bias_instability_is_a_stationary_gauss_markov_process():
    B, tau = 1e-4, 5.0
    p = _white_walk(1e-5, 0.0, bias_instability=B, correlation_time_s=tau)
    res = sim.simulate_array(
        Static(), "axes", p, 2000.0, 20.0, seed=5, n_imus=4, keep_biases=True, truth_rate_hz=0
    )
    b = np.concatenate([res.biases[f"imu{i + 1}"][0] for i in range(4)], axis=1)  # (n, 12)
    sigma = 0.664 * B / 0.6174
    np.testing.assert_allclose(b.std(0).mean(), sigma, rtol=0.05)
    lag = int(tau * 20.0)
    rho = np.mean(b[lag:] * b[:-lag]) / np.mean(b * b)
    assert rho == pytest.approx(np.exp(-1.0), abs=0.04)
    # Stationary from the first sample: across 900 independent processes b[0] has spread σ.
    start = sim.simulate_array(
        Static(), "axes", p, 0.1, 20.0, seed=6, n_imus=300, keep_biases=True, truth_rate_hz=0
    )
    b0 = np.array([start.biases[n][0][0] for n in start.imus])
    assert np.sqrt(np.mean(b0**2)) == pytest.approx(sigma, rel=0.1)


def test_quantization_rounds_to_the_lsb():
    p = get_preset("mems")
    q = sim.simulate_array(Static(), "axes", p, 10.0, 100.0, seed=2, n_imus=2)
    u = sim.simulate_array(
        Static(),
        "axes",
        replace(p, gyro=replace(p.gyro, lsb=0.0), accel=replace(p.accel, lsb=0.0)),
        10.0,
        100.0,
        seed=2,
        n_imus=2,
    )
    for name in q.imus:
        for sensor in ("gyro", "accel"):
            lsb = getattr(p, sensor).lsb
            got, raw = getattr(q.imus[name], sensor), getattr(u.imus[name], sensor)
            np.testing.assert_allclose(got / lsb, np.round(got / lsb), atol=1e-6)
            assert np.abs(got - raw).max() <= lsb / 2 * (1 + 1e-9)
            assert np.abs(got - raw).std() > lsb / 10  # rounding actually happened


def test_turn_on_bias_spread_matches_the_preset():
    p = get_preset("mems")
    res = sim.simulate_array(
        Static(), "axes", p, 0.05, 100.0, seed=9, n_imus=300, keep_biases=True, truth_rate_hz=0
    )
    b0 = np.array([res.biases[n][0][0] for n in res.imus])  # (300, 3) gyro bias at t=0
    np.testing.assert_allclose(b0.std(), p.gyro.turn_on_bias[0], rtol=0.1)


# --- determinism and timing ----------------------------------------------------------------------


def test_seed_reproduces_exactly_and_independent_of_chunking_and_array_size():
    motion = ground_robot(hallway_loop(), speed=0.8)
    a = sim.simulate_array(motion, "axes", "mems", 20.0, 100.0, seed=7, n_imus=3)
    b = sim.simulate_array(motion, "axes", "mems", 20.0, 100.0, seed=7, n_imus=5, chunk_size=333)
    c = sim.simulate_array(motion, "axes", "mems", 20.0, 100.0, seed=8, n_imus=3)
    for name in a.imus:
        assert np.array_equal(a.imus[name].gyro, b.imus[name].gyro)
        assert np.array_equal(a.imus[name].accel, b.imus[name].accel)
        assert not np.allclose(a.imus[name].gyro, c.imus[name].gyro)
    assert not np.allclose(a.imus["imu1"].gyro - a.imus["imu2"].gyro, 0.0)  # IMUs have independent noise


def test_independent_clocks_have_their_own_phase_rate_and_jitter():
    timing = sim.Timing.independent(clock_ppm_sigma=50.0, stamp_jitter_s=0.4e-3)
    res = sim.simulate_array(
        Static(), "axes", "mems", 200.0, 100.0, seed=4, n_imus=6, timing=timing, truth_rate_hz=0
    )
    period = 1e7
    phases = np.array([res.sample_times_ns[n][0] for n in res.imus]) - 0
    assert np.all((phases >= 0) & (phases < period)) and len(set(phases.tolist())) == 6
    rates = [1e9 * (len(t) - 1) / (t[-1] - t[0]) for t in res.sample_times_ns.values()]
    assert np.std(rates) > 100.0 * 5e-6 and np.max(np.abs(np.array(rates) - 100.0)) < 100.0 * 300e-6
    jitter = np.concatenate([res.imus[n].t_ns - res.sample_times_ns[n] for n in res.imus]) * 1e-9
    assert jitter.std() == pytest.approx(0.4e-3, rel=0.05)
    sync = sim.simulate_array(Static(), "axes", "mems", 2.0, 100.0, seed=4, n_imus=2, truth_rate_hz=0)
    np.testing.assert_array_equal(sync.imus["imu1"].t_ns, np.arange(201) * 10_000_000)
    np.testing.assert_array_equal(sync.imus["imu1"].t_ns, sync.imus["imu2"].t_ns)


# --- presets and layouts --------------------------------------------------------------------------


def test_presets_load_with_sources_and_the_corrected_tactical_vrw():
    for name, p in PRESETS.items():
        assert get_preset(name) is p and p.sources and p.rate_hz > 0
        d = p.densities()
        assert d.gyro_white > 0 and d.accel_white > 0 and d.gyro_walk > 0 and d.accel_walk > 0
    tac = get_preset("tactical")
    assert tac.accel.white.mean() == pytest.approx(1.3e-4, rel=0.03)  # the paper's 1.30e-3, corrected
    assert get_preset("mems").gyro.white.mean() / tac.gyro.white.mean() > 1.0
    with pytest.raises(VimuError, match="unknown preset"):
        get_preset("navigation")


def test_mems_preset_equals_the_authors_allan_csv(magpie_dir):
    rows = list(csv.reader((magpie_dir / "allan_parameters_authors.csv").open()))[1:]
    table, imu = {}, None
    for row in rows:
        imu = row[0] or imu
        if row[1]:
            table[(imu, row[1])] = [float(v) for v in row[2:]]
    for imu, values in MAGPIE_ALLAN.items():
        for col, key in enumerate(("WN", "RW", "QN", "BI")):
            assert values[key] == tuple(table[(imu, ax)][col] for ax in ("GX", "GY", "GZ", "AX", "AY", "AZ"))
    gyro_wn = [table[(i, a)][0] for i in MAGPIE_ALLAN for a in ("GX", "GY", "GZ")]
    assert get_preset("mems").gyro.white.mean() == pytest.approx(np.mean(gyro_wn), rel=1e-12)


def test_magpie_layout_equals_the_kalibr_file(magpie_dir):
    from vimu.datasets.kalibr import read_imu_chain

    chain = read_imu_chain(magpie_dir / "kalibr_imu_chain.yaml")
    for c in magpie_calibrations(5):
        ref = chain[c.name]
        for field in ("R_imu_body", "p_body_imu", "accel_M", "gyro_M", "C_gyro_imu", "gyro_A"):
            np.testing.assert_allclose(getattr(c, field), getattr(ref, field), atol=1e-15, err_msg=field)
        assert c.time_offset_s == ref.time_offset_s and c.topic == ref.topic
    spacing = np.linalg.norm(np.diff([c.p_body_imu for c in magpie_calibrations(5)], axis=0), axis=1)
    np.testing.assert_allclose(spacing, 0.077, atol=0.002)  # "about 7.7 cm apart"


def test_axes_and_cube_layouts():
    axes = sim.layout("axes", 18)
    pos = np.array([c.p_body_imu for c in axes])
    np.testing.assert_allclose(
        pos[:6], 0.1 * np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]])
    )
    np.testing.assert_allclose(np.linalg.norm(pos, axis=1), np.repeat([0.1, 0.2, 0.3], 6))
    cube = np.array([c.p_body_imu for c in sim.layout("cube", 26, spacing=0.2)])
    np.testing.assert_allclose(np.abs(cube[:8]), 0.1)  # corners first
    np.testing.assert_allclose(cube.mean(0), 0.0, atol=1e-15)
    assert len({tuple(p) for p in cube.round(9)}) == 26
    with pytest.raises(VimuError, match="at most 26"):
        sim.layout("cube", 27)
    with pytest.raises(VimuError, match="1..5"):
        sim.layout("magpie", 6)
    with pytest.raises(VimuError, match="unknown layout"):
        sim.layout("hexagon", 3)
    with pytest.raises(VimuError, match="repeat"):
        sim.simulate_array(Static(), sim.layout("axes", 1) * 2, "mems", 1.0)


# --- the CLI folder --------------------------------------------------------------------------------


def test_cli_writes_a_folder_that_reads_back_and_fuses(tmp_path, capsys):
    from vimu.datasets.imu_csv import read_imu_csv
    from vimu.datasets.kalibr import read_imu_chain
    from vimu.datasets.tum import read_tum

    out = tmp_path / "sim"
    args = [
        "simulate",
        "--preset",
        "mems",
        "--n",
        "4",
        "--layout",
        "axes",
        "--duration",
        "12",
        "--rate",
        "100",
    ]
    assert main(args + ["--seed", "3", "--motion", "spline", "--out", str(out)]) == 0
    chain = read_imu_chain(out / "kalibr_imu_chain.yaml")
    assert list(chain) == ["imu1", "imu2", "imu3", "imu4"]
    assert chain["imu1"].noise.gyro_white == pytest.approx(get_preset("mems").gyro.white.mean())
    samples = read_imu_csv(out / "imu2.csv")
    assert len(samples) == 1201 and samples.t_ns[0] == 1_700_000_000_000_000_000
    still = samples.accel[:150]  # the first 2 s stand still with z up: only noise and constant bias
    assert np.all(still.std(0) < 0.02) and np.median(still[:, 2]) > 9.0
    gt = read_tum(out / "gt.txt")
    assert len(gt) == 1201 and gt.t_ns[0] == samples.t_ns[0]
    assert (out / "simulation.json").is_file()
    capsys.readouterr()
    assert (
        main(
            ["fuse", "--calib", str(out / "kalibr_imu_chain.yaml"), "--out", str(out / "v.csv")]
            + [str(out / f"imu{i}.csv") for i in range(1, 5)]
        )
        == 0
    )
    fused = read_imu_csv(out / "v.csv")
    assert len(fused) == 1201


def test_cli_layout_csv_and_bad_layout_file(tmp_path, capsys):
    layout = tmp_path / "layout.csv"
    layout.write_text("name,px,py,pz,qx,qy,qz,qw\nA,0.1,0,0,0,0,0,1\nB,-0.1,0,0,0,0,0.7071068,0.7071068\n")
    out = tmp_path / "sim"
    assert main(["simulate", "--layout", str(layout), "--duration", "2", "--out", str(out)]) == 0
    assert (out / "A.csv").is_file() and (out / "B.csv").is_file()
    bad = tmp_path / "bad.csv"
    bad.write_text("name,px,py,pz\nA,0,0,0\n")
    capsys.readouterr()
    assert main(["simulate", "--layout", str(bad), "--duration", "2", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "bad.csv" in err and "missing columns" in err and len(err.strip().splitlines()) == 1
    assert main(["simulate", "--layout", "nowhere.yaml", "--out", str(out)]) == 2


def test_gauss_markov_adev_peak_sits_on_the_bias_instability_floor():
    allantools = pytest.importorskip("allantools")
    B, tau, rate = 2e-4, 1.0, 20.0
    p = _white_walk(0.0, 0.0, bias_instability=B, correlation_time_s=tau)
    res = sim.simulate_array(
        Static(), "axes", p, 4000.0, rate, seed=21, n_imus=1, keep_biases=True, truth_rate_hz=0
    )
    b = res.biases["imu1"][0]
    taus = np.geomspace(0.5, 8.0, 25)
    peaks = [allantools.oadev(b[:, k], rate=rate, data_type="freq", taus=taus)[1].max() for k in range(3)]
    np.testing.assert_allclose(np.mean(peaks), 0.664 * B, rtol=0.05)


def test_cli_layout_from_the_real_kalibr_chain(magpie_dir, tmp_path):
    from vimu.datasets.kalibr import read_imu_chain

    out = tmp_path / "sim"
    yaml_path = magpie_dir / "kalibr_imu_chain.yaml"
    assert (
        main(["simulate", "--layout", str(yaml_path), "--duration", "2", "--rate", "105", "--out", str(out)])
        == 0
    )
    src, got = read_imu_chain(yaml_path), read_imu_chain(out / "kalibr_imu_chain.yaml")
    assert list(got) == list(src) == [f"imu{i}" for i in range(6)]
    for name in src:
        np.testing.assert_allclose(got[name].gyro_M, src[name].gyro_M, rtol=1e-15)
        np.testing.assert_allclose(got[name].p_body_imu, src[name].p_body_imu, atol=1e-15)
    assert main(["simulate", "--layout", str(yaml_path), "--n", "7", "--out", str(out)]) == 2
    assert main(["simulate", "--layout", "axes", "--truth-rate", "0", "--out", str(out)]) == 2


def test_per_imu_presets_give_each_imu_its_own_allan_noise():
    from vimu.fusion.presets import magpie_allan_presets

    presets = {n: p.white_and_walk() for n, p in magpie_allan_presets().items()}
    rate = 100.0
    res = sim.simulate_array(
        Static(), magpie_calibrations(5), presets, 600.0, rate, seed=13, keep_biases=True
    )
    for name, p in presets.items():
        gyro_noise = res.imus[name].gyro - res.biases[name][0]
        np.testing.assert_allclose(gyro_noise.std(0), p.gyro.white * np.sqrt(rate), rtol=0.03)
        assert res.calibrations[name].noise == p.densities()
    assert res.presets["imu4"] is presets["imu4"]
    with pytest.raises(VimuError, match="no preset for IMUs"):
        sim.simulate_array(Static(), magpie_calibrations(5), {"imu1": "mems"}, 1.0)


def test_truth_is_the_same_in_chunks():
    motion = ground_robot(hallway_loop(), speed=0.8)
    a = sim.simulate_array(motion, "axes", "mems", 30.0, 100.0, seed=0, n_imus=1, truth_rate_hz=100.0)
    b = sim.simulate_array(
        motion, "axes", "mems", 30.0, 100.0, seed=0, n_imus=1, truth_rate_hz=100.0, chunk_size=77
    )
    for field in ("t_ns", "R_world_body", "p_world_body", "v_world", "a_world", "omega_body", "alpha_body"):
        np.testing.assert_array_equal(getattr(a.truth, field), getattr(b.truth, field))
    np.testing.assert_array_equal(a.truth.p_world_body, motion.state(a.truth.t_ns).p_world_body)


def test_random_intrinsics_follow_the_preset_tolerances_and_the_seed():
    p = get_preset("mems")
    calibs = sim.layout("axes", 200)
    a = sim.randomize_intrinsics(calibs, p, seed=1)
    b = sim.randomize_intrinsics(calibs, p, seed=1)
    assert all(np.array_equal(x.gyro_M, y.gyro_M) for x, y in zip(a, b, strict=True))
    scale = np.array([np.diag(c.gyro_M) for c in a]) - 1.0
    lower = np.array([c.accel_M[np.tril_indices(3, -1)] for c in a])
    assert np.all(np.triu(a[0].accel_M, 1) == 0.0)  # Kalibr's lower-triangular form
    np.testing.assert_allclose(scale.std(), p.scale_sigma, rtol=0.1)
    np.testing.assert_allclose(lower.std(), p.misalignment_sigma_rad, rtol=0.1)
    angles = np.array([Rotation.from_matrix(c.C_gyro_imu).magnitude() for c in a])
    assert np.median(angles) == pytest.approx(1.54 * p.misalignment_sigma_rad, rel=0.15)  # χ₃ median


@pytest.mark.slow
def test_cli_output_runs_through_vimu_allan(tmp_path, capsys):
    import json

    out = tmp_path / "static"
    assert (
        main(["simulate", "--n", "1", "--duration", "300", "--rate", "100", "--seed", "5", "--out", str(out)])
        == 0
    )
    assert main(["allan", str(out / "imu1.csv"), "--out", str(out / "allan")]) == 0
    fit = json.loads((out / "allan" / "allan.json").read_text())["channels"]
    p = get_preset("mems")
    # The LSB adds (LSB²/12)/f to N²: +0.4 % on the gyro, +0.05 % on the accelerometer.
    for ch in ("gx", "gy", "gz"):
        assert fit[ch]["white"]["value"] == pytest.approx(p.gyro.white[0], rel=0.05)
    for ch in ("ax", "ay", "az"):
        assert fit[ch]["white"]["value"] == pytest.approx(p.accel.white[0], rel=0.05)
