"""``ucika-bag fit``: swims of known coefficients come back; a swim the model cannot represent says so; bad input is one line."""

import json
import subprocess
import sys

import numpy as np
import pytest
import yaml

import bench_fit

pytestmark = pytest.mark.timeout(600)


def ucika_bag(*args):
    return subprocess.run([sys.executable, "-m", "ucika_sim.cli.bag", *args], capture_output=True, text=True, timeout=500)


@pytest.fixture(scope="module")
def swims(tmp_path_factory):
    """Three gaits of 12 s with the benchmark's noise, and one with a side force the model lacks."""
    root = tmp_path_factory.mktemp("swims")
    rng = np.random.default_rng(3)
    bags = []
    for k, (amplitude, frequency) in enumerate(bench_fit.GAITS):
        t, x, y, theta, design = bench_fit.truth_trajectory(amplitude, frequency, 12.0)
        bags.append(str(bench_fit.write_swim_bag(root / f"gait{k}", t, x, y, theta, rng, design)))
    t, x, y, theta, _design = bench_fit.mismatched_trajectory(0.5, 1.5, 12.0, side_force_n=0.1)
    odd = str(bench_fit.write_swim_bag(root / "odd", t, x, y, theta, rng))
    return root, bags, odd


def test_a_motor_driven_swim_gives_the_motor_too(tmp_path):
    # R, k_t = k_e, eta_g and i0 from /motor_state (voltage, current, joint torque) and the tail's angles.
    rng = np.random.default_rng(5)
    bags = []
    for k, (amplitude, frequency) in enumerate(bench_fit.MOTOR_GAITS[:2]):
        t, x, y, theta, design, driver = bench_fit.motor_trajectory(amplitude, frequency, 12.0)
        bags.append(str(bench_fit.write_swim_bag(tmp_path / f"motor{k}", t, x, y, theta, rng, design, driver)))
    done = ucika_bag("fit", *bags, "--design", str(tmp_path / "motor0_design.json"), "--json", "-o", str(tmp_path / "fit"))
    assert done.returncode == 0, done.stderr
    motor = json.loads(done.stdout)["motor"]
    truth = {"torque_constant_nm_per_a": 0.011, **bench_fit.MOTOR_TRUTH}
    for name, entry in motor["coefficients"].items():
        assert abs(entry["value"] / truth[name] - 1) < 0.05, (name, entry)
    assert "rotor_inertia_kg_m2" in motor["not_identified"]
    parameters = yaml.safe_load((tmp_path / "fit" / "fitted_parameters.yaml").read_text())["/**"]["ros__parameters"]
    assert parameters["back_emf_constant_v_s_per_rad"] == parameters["torque_constant_nm_per_a"]  # one constant
    assert abs(parameters["resistance_ohm"] - 2.5) < 0.125
    # --no-motor leaves the motor alone
    done = ucika_bag("fit", bags[0], "--design", str(tmp_path / "motor0_design.json"), "--no-motor", "--json", "-o", str(tmp_path / "f2"))
    assert done.returncode == 0 and json.loads(done.stdout)["motor"] == {}, done.stderr


def test_known_coefficients_come_back_within_5_percent_or_inside_their_interval(swims):
    root, bags, _odd = swims
    done = ucika_bag("fit", *bags, "--design", str(root / "gait0_design.json"), "--segment", "5", "--json", "-o", str(root / "fit"))
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout)
    for name, entry in report["coefficients"].items():
        truth = bench_fit.TRUTH[name]
        low, high = entry["interval_95"]
        assert abs(entry["value"] / truth - 1) < 0.05 or low <= truth <= high, (name, entry)
        assert entry["standard_error"] > 0 and entry["input_spread"] > 0  # the tail input's share counted too
    assert report["residuals"]["reduced_chi2"] < 2.0 and not report["residuals"]["model_mismatch"]
    assert set(report["tail_input"].values()) == {"harmonic"}
    assert report["validation"]["segments"] >= 1 and report["validation"]["mean_speed_error_mps"] < 0.01
    # The drag split between the fin's profile and the body is what these swims leave open: named.
    assert {(pair["a"], pair["b"]) for pair in report["not_told_apart"]} <= {("fin_profile_drag_coefficient", "body_drag_factor")}
    folder = root / "fit"
    for name in ("fit.json", "fit.md", "fitted_parameters.yaml", "fit.png"):
        assert (folder / name).stat().st_size > 200, name
    parameters = yaml.safe_load((folder / "fitted_parameters.yaml").read_text())["/**"]["ros__parameters"]
    assert set(parameters) == set(report["coefficients"]) and all(isinstance(v, float) for v in parameters.values())
    assert "C_D0" in (folder / "fit.md").read_text()


def test_a_swim_the_model_cannot_represent_is_named_by_its_residuals(swims):
    root, _bags, odd = swims
    done = ucika_bag("fit", odd, "--design", str(root / "gait0_design.json"), "--json", "-o", str(root / "odd_fit"))
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout)
    assert report["residuals"]["model_mismatch"] and report["residuals"]["reduced_chi2"] > 4.0
    assert any("does not explain" in line for line in report["verdict"])


def test_the_fitted_parameters_file_is_taken_by_ucika_main(swims, tmp_path):
    from ucika_optimiser.main_job import checked_params_file

    root, bags, _odd = swims
    path = root / "fit" / "fitted_parameters.yaml"
    if not path.exists():
        pytest.skip("the fit test writes the file")
    assert checked_params_file(path) == path.resolve()
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump({"/**": {"ros__parameters": {"body_drag_factor": 50.0}}}))
    with pytest.raises(ValueError, match="body_drag_factor = 50.0 is invalid"):
        checked_params_file(bad)
    bad.write_text("[1, 2")
    with pytest.raises(ValueError, match="not YAML"):
        checked_params_file(bad)


@pytest.mark.parametrize("args, words", [
    (["--fit", "C_X"], "'C_X' is not a coefficient to fit"),
    (["--segment", "0"], "'0' is invalid"),
    (["--position-noise", "nan"], "'nan' is invalid"),
    ([], "no design for the swim"),
], ids=["unknown_coefficient", "zero_segment", "nan_noise", "no_design"])
def test_bad_requests_are_one_line(swims, args, words):
    _root, bags, _odd = swims
    done = ucika_bag("fit", bags[0], *args)
    lines = done.stderr.strip().splitlines()
    assert done.returncode in (1, 2) and len(lines) == 1 and words in lines[0], done.stderr
    assert "Traceback" not in done.stderr


def test_a_bag_without_a_tail_joint_is_one_line(tmp_path, swims):
    from geometry_msgs.msg import PoseStamped
    from ucika_sim.bag import BagWriter

    root, _bags, _odd = swims
    with BagWriter(tmp_path / "pose_only") as bag:
        for k in range(100):
            bag.write("/pose", PoseStamped(), 10**9 + k * 10**7)
    done = ucika_bag("fit", str(tmp_path / "pose_only"), "--design", str(root / "gait0_design.json"))
    assert done.returncode == 1 and "JointState" in done.stderr and len(done.stderr.strip().splitlines()) == 1, done.stderr


def test_the_optimiser_takes_the_fitted_coefficients_from_a_parameters_file(tmp_path):
    # ucika-main --params-file passes the file to the optimiser: its run's model must carry the values.
    path = tmp_path / "fitted_parameters.yaml"
    path.write_text(yaml.safe_dump({"/**": {"ros__parameters": {"fin_profile_drag_coefficient": 0.041, "body_drag_factor": 1.29}}}))
    script = (
        "import rclpy, sys\n"
        "from ucika_optimiser.ros.optimiser_node import OptimiserNode\n"
        f"rclpy.init(args=['optimiser', '--ros-args', '-p', 'model:=physical', '--params-file', {str(path)!r}])\n"
        "model = OptimiserNode().run_settings().model\n"
        "print(model.fin_profile_drag_coefficient, model.body_drag_factor, model.fin_crossflow_drag_coefficient)\n"
    )
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["0.041", "1.29", "1.2"]  # the rest stays the physical model's
