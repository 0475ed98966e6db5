"""`d3former.register` / `Registrar` against `d3former register --json` on the real pair."""

import threading
import time

import numpy as np
import pytest

import d3former
from conftest import cli_json


def assert_same_as_cli(reg, v):
    """Bit for bit: the CLI prints shortest round-trip f64 text, which parses back exactly."""
    assert reg.T_target_source.dtype == np.float64 and reg.T_target_source.shape == (4, 4)
    assert reg.T_target_source.tolist() == v["T_target_source"]
    assert reg.inliers == v["inliers"]
    assert reg.num_correspondences == v["num_correspondences"]
    assert (reg.fitness, reg.inlier_rmse_m, reg.fitness_threshold_m) == (v["fitness"], v["inlier_rmse_m"], v["fitness_threshold_m"])
    assert reg.correspondence_inlier_rmse_m == v["correspondence_inlier_rmse_m"]
    assert (reg.method, reg.estimator, reg.scene) == (v["method"], v["estimator"], v["scene"])


def test_fpfh_gives_the_cli_bits(cli, pair_paths, pair):
    v = cli_json(cli, *pair_paths)
    reg = d3former.register(*pair)
    assert_same_as_cli(reg, v)
    assert reg.inliers >= 3 and 0.0 < reg.correspondence_inlier_rmse_m < 0.1
    assert 0.2 < reg.fitness <= 1.0 and 0.0 < reg.inlier_rmse_m < reg.fitness_threshold_m == 0.05
    for stage in ["describe_source", "describe_target", "match", "pose", "fitness", "total"]:
        assert reg.timings_ms[stage] >= 0.0, reg.timings_ms


def test_learned_gives_the_cli_bits(cli, pair_paths, pair):
    v = cli_json(cli, *pair_paths, "--method", "learned", "--estimator", "lgr", "--samples", "1000")
    reg = d3former.register(*pair, method="learned", estimator="lgr", samples=1000)
    assert_same_as_cli(reg, v)
    assert "backbone_source" in reg.timings_ms


def test_fpfh_samples_subset_the_correspondences_as_the_cli_does(cli, pair_paths, pair):
    v = cli_json(cli, *pair_paths, "--samples", "300", "--seed", "7", "--ransac-iters", "5000")
    reg = d3former.register(*pair, samples=300, seed=7, ransac_iters=5000)
    assert_same_as_cli(reg, v)
    assert reg.num_correspondences == 300
    full = d3former.register(*pair, seed=7, ransac_iters=5000)
    assert full.num_correspondences > 300


def test_float32_input_and_read_cloud_give_the_same_bits(pair_paths, pair):
    as_f64 = d3former.register(*pair, ransac_iters=5000)
    as_f32 = d3former.register(*(a.astype(np.float32) for a in pair), ransac_iters=5000)
    read = [d3former.read_cloud(p) for p in pair_paths]
    assert read[0].dtype == np.float32 and read[0].shape == pair[0].shape
    np.testing.assert_array_equal(read[0], pair[0].astype(np.float32))
    from_files = d3former.register(*read, ransac_iters=5000)
    assert as_f32.T_target_source.tolist() == as_f64.T_target_source.tolist()
    assert from_files.T_target_source.tolist() == as_f64.T_target_source.tolist()


def test_registrar_loads_once_and_registers_many_pairs(pair):
    source, target = pair
    # RANSAC, the default estimator: with the default indoor model (the invariant
    # indoor-small-cyl, 3 % inliers on this pair) LGR misses the swapped pair (RRE 128 deg;
    # models/indoor-small-cyl/MODEL_CARD.md, Limits).
    registrar = d3former.Registrar(method="learned", estimator="ransac", scene="indoor")
    assert (registrar.method, registrar.estimator) == ("learned", "ransac")
    first = registrar.register(source, target)
    again = registrar.register(source, target)
    swapped = registrar.register(target, source)
    one_off = d3former.register(source, target, method="learned", estimator="ransac", scene="indoor")
    assert first.T_target_source.tolist() == again.T_target_source.tolist() == one_off.T_target_source.tolist()
    # The reverse pair gives (roughly) the inverse transform.
    product = swapped.T_target_source @ first.T_target_source
    assert np.abs(product[:3, :3] - np.eye(3)).max() < 0.1, product


def test_the_gil_is_released_while_registering(pair):
    count = [0]
    stop = threading.Event()

    def spin():
        while not stop.is_set():
            count[0] += 1

    spinner = threading.Thread(target=spin)
    spinner.start()
    try:
        time.sleep(0.05)
        before = count[0]
        reg = d3former.register(*pair, ransac_iters=20000)
        during = count[0] - before
    finally:
        stop.set()
        spinner.join()
    # With the GIL held, the spinning thread could not run during the call at all.
    assert during > 10000, f"only {during} Python increments during a {reg.timings_ms['total']:.0f} ms call"


@pytest.mark.parametrize(
    "bad, what",
    [
        (np.zeros((10, 2)), "shape"),
        (np.zeros(30), "shape"),
        (np.zeros((0, 3)), "no points"),
        (np.array([[0.0, 0.0, 0.0], [np.nan, 1.0, 2.0]]), "row 1 is not finite"),
        (np.array([[np.inf, 0.0, 0.0]] * 4), "row 0 is not finite"),
        (np.zeros((4, 3), dtype=np.int64), "float32 or float64"),
    ],
)
def test_bad_arrays_raise_value_error(pair, bad, what):
    with pytest.raises(ValueError, match=what):
        d3former.register(bad, pair[1])
    with pytest.raises(ValueError, match=what):
        d3former.Registrar().register(pair[0], bad)


def test_bad_options_raise_value_error_naming_the_valid_values(pair):
    with pytest.raises(ValueError, match="expected learned or fpfh"):
        d3former.register(*pair, method="icp")
    with pytest.raises(ValueError, match="svd, lgr, ransac"):
        d3former.register(*pair, estimator="icp")
    with pytest.raises(ValueError, match="voxel_size"):
        d3former.register(*pair, voxel_size=-1.0)


def test_a_failed_registration_has_the_cli_message(cli, pair_paths, pair):
    out = cli("register", *pair_paths, "--ransac-iters", "1")
    assert out.returncode == 1
    with pytest.raises(d3former.RegistrationError) as err:
        d3former.register(*pair, ransac_iters=1)
    message = str(err.value)
    assert "--ransac-iters" in message and message in out.stderr, (message, out.stderr)


def test_millimetre_clouds_fail_with_a_units_hint(pair):
    with pytest.raises(d3former.RegistrationError, match="millimetres"):
        d3former.register(pair[0] * 1000.0, pair[1] * 1000.0)


def test_missing_files_raise_os_error(tmp_path):
    with pytest.raises(FileNotFoundError):
        d3former.read_cloud(tmp_path / "nope.ply")
    bad = tmp_path / "bad.npy"
    bad.write_bytes(b"not numpy")
    with pytest.raises(ValueError, match="bad.npy"):
        d3former.read_cloud(bad)
