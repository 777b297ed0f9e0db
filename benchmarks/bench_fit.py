"""``ucika-bag fit`` on swims of known coefficients: how close it comes back, how sure it says it is, how long it takes.

    python benchmarks/bench_fit.py            # 3 gaits, 3 bags of 20 s, the noise below

The swims are episodes of the project's physical model (the tail following
its harmonic command, the heading held) with C_D0 0.04, C_Dn 1.0, k_B 1.3
(the model's defaults are 0.03, 1.2, 1.0), recorded as a bag of
``geometry_msgs/PoseStamped`` and ``sensor_msgs/JointState`` at 50 Hz with
noise added: 1 mm on each position coordinate (an optical motion-capture
system) and 0.002 rad on the tail angle (a 12-bit encoder, 0.0015 rad a
step). A fourth bag adds a steady side force the model cannot represent (a
cross-current's push; a linear body drag is not such a case: the fin's
profile drag, proportional to the body speed at low speed, represents it):
its residuals must say so.
"""

from __future__ import annotations

import json
import pathlib
import subprocess
import sys
import tempfile
import time

import numpy as np

TRUTH = {"fin_profile_drag_coefficient": 0.04, "fin_crossflow_drag_coefficient": 1.0, "body_drag_factor": 1.3}
#: (amplitude [rad], frequency [Hz]) of the three gaits.
GAITS = ((0.5, 1.5), (0.35, 2.0), (0.5, 1.0))
POSITION_NOISE_M = 0.001
ANGLE_NOISE_RAD = 0.002
SAMPLE_PERIOD_S = 0.02
STAMP_ORIGIN_S = 1000.0


def truth_trajectory(amplitude_rad, frequency_hz, duration_s, truth=TRUTH):
    """Times (m,), x, y (m,) and the tail angle (m,) of an episode of the physical model with ``truth``."""
    from ucika_sim.physics.batch import simulate_trajectory
    from ucika_sim.physics.design import TABLE1
    from ucika_sim.physics.episode import EpisodeSettings
    from ucika_sim.physics.model_options import PHYSICAL

    design = TABLE1.replace(amplitude_rad=amplitude_rad, frequency_hz=frequency_hz)
    options = PHYSICAL.replace(tail_model="kinematic", **truth)
    trajectory = simulate_trajectory(design, EpisodeSettings(duration_s=duration_s, steady_start_s=duration_s / 2),
                                     sample_period_s=SAMPLE_PERIOD_S, options=options)
    return trajectory.time_s, trajectory.x_m, trajectory.y_m, trajectory.tail[0], design


#: The motor of the motor-driven swims: the stand-in motor with R = 2.5 ohm, eta_g 0.7, i0 0.15 A.
MOTOR_TRUTH = {"resistance_ohm": 2.5, "gearbox_efficiency": 0.7, "no_load_current_a": 0.15}
#: The motor-driven swims' fin (a smaller one than Table 1's, which keeps the stand-in motor saturated) and gaits.
MOTOR_FIN = {"fin_span_m": 0.08, "fin_half_chord_m": 0.025}
MOTOR_GAITS = ((0.5, 1.5), (0.3, 2.0), (0.5, 1.0))
#: A motor driver's current and voltage sensing (a 12-bit ADC over a few amps and volts) and a joint torque estimate.
CURRENT_NOISE_A, VOLTAGE_NOISE_V, TORQUE_NOISE_NM = 0.005, 0.01, 0.0005


def motor_trajectory(amplitude_rad, frequency_hz, duration_s, truth=TRUTH, motor_truth=MOTOR_TRUTH):
    """An episode of the physical model with its motor-driven tail: times, x, y, tail angle, design, and the
    driver's (voltage [V], current [A], joint torque [N m]) at each sample."""
    from ucika_sim.physics.batch import simulate_trajectory
    from ucika_sim.physics.design import TABLE1
    from ucika_sim.physics.episode import EpisodeSettings
    from ucika_sim.physics.model import N_SWITCHES, consistent_modes, motor_drive, physical_coefficients
    from ucika_sim.physics.model_options import PHYSICAL, STAND_IN_MOTOR

    design = TABLE1.replace(amplitude_rad=amplitude_rad, frequency_hz=frequency_hz, **MOTOR_FIN)
    options = PHYSICAL.replace(**truth)
    motor = STAND_IN_MOTOR.replace(**motor_truth)
    trajectory = simulate_trajectory(design, EpisodeSettings(duration_s=duration_s, steady_start_s=duration_s / 2),
                                     sample_period_s=SAMPLE_PERIOD_S, options=options, motor=motor)
    c = physical_coefficients(design.as_array(), options, motor)
    w = 2 * np.pi * frequency_hz
    driver = []
    for t, theta, dtheta in zip(trajectory.time_s, trajectory.tail[0], trajectory.tail[1]):
        command, rate = -amplitude_rad * np.sin(w * t), -amplitude_rad * w * np.cos(w * t)
        modes = np.ones(N_SWITCHES)
        consistent_modes(theta, dtheta, command, rate, c, modes)
        voltage, current, joint_torque = motor_drive(theta, dtheta, command, rate, c, modes, np.empty(N_SWITCHES))[:3]
        driver.append((voltage, current, joint_torque, modes[0] > 0 or modes[1] < 0, modes[2] > 0 or modes[3] < 0))
    return trajectory.time_s, trajectory.x_m, trajectory.y_m, trajectory.tail[0], design, np.array(driver)


def mismatched_trajectory(amplitude_rad, frequency_hz, duration_s, side_force_n):
    """As :func:`truth_trajectory`, with a steady side force the model does not have (integrated with the fit's own kernel)."""
    from ucika_sim.physics import identification as idf
    from ucika_sim.physics.design import TABLE1

    design = TABLE1.replace(amplitude_rad=amplitude_rad, frequency_hz=frequency_hz)
    problem = idf.FitProblem(design)
    c = problem.coefficients([TRUTH[name] for name in problem.names])
    step = 0.001
    n_steps = int(round(duration_s / step))
    w = 2 * np.pi * frequency_hz
    half = 0.5 * step * np.arange(2 * n_steps + 1)
    tail = np.stack([-amplitude_rad * np.sin(w * half), -amplitude_rad * w * np.cos(w * half), amplitude_rad * w * w * np.sin(w * half)], axis=-1)
    states = idf.integrate_segment(np.array([0.0, 0.0, 0.05, 0.0]), step, n_steps, tail, c, side_force_n)
    stride = int(round(SAMPLE_PERIOD_S / step))
    return half[::2][::stride], states[::stride, 0], states[::stride, 1], tail[::2][::stride, 0], design


def write_swim_bag(folder, time_s, x_m, y_m, tail_rad, rng, design=None, driver=None):
    """A bag of /pose and /joint_states with the stated noise (and /motor_state from ``driver``, (m, 5):
    voltage, current, joint torque, voltage and current saturated); with ``design``, a design.json beside it."""
    from builtin_interfaces.msg import Time
    from geometry_msgs.msg import PoseStamped
    from sensor_msgs.msg import JointState
    from ucika_msgs.msg import MotorState
    from ucika_sim.bag import BagWriter

    folder = pathlib.Path(folder)
    x = x_m + rng.normal(0.0, POSITION_NOISE_M, len(time_s))
    y = y_m + rng.normal(0.0, POSITION_NOISE_M, len(time_s))
    theta = tail_rad + rng.normal(0.0, ANGLE_NOISE_RAD, len(time_s))
    with BagWriter(folder) as bag:
        for k, t in enumerate(time_s):
            ns = int(round((STAMP_ORIGIN_S + t) * 1e9))
            stamp = Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
            pose = PoseStamped()
            pose.header.stamp, pose.header.frame_id = stamp, "odom"
            pose.pose.position.x, pose.pose.position.y = float(x[k]), float(y[k])
            pose.pose.orientation.w = 1.0
            bag.write("/pose", pose, ns)
            joint = JointState(name=["tail_joint"], position=[float(theta[k])])
            joint.header.stamp = stamp
            bag.write("/joint_states", joint, ns)
            if driver is not None:
                state = MotorState()
                state.header.stamp = stamp
                state.voltage_v = float(driver[k, 0] + rng.normal(0.0, VOLTAGE_NOISE_V))
                state.current_a = float(driver[k, 1] + rng.normal(0.0, CURRENT_NOISE_A))
                state.joint_torque_nm = float(driver[k, 2] + rng.normal(0.0, TORQUE_NOISE_NM))
                state.voltage_saturated, state.current_saturated = bool(driver[k, 3]), bool(driver[k, 4])
                bag.write("/motor_state", state, ns)
    if design is not None:
        (folder.parent / f"{folder.name}_design.json").write_text(json.dumps({n: getattr(design, n) for n in design.__dataclass_fields__}))
    return folder


def ucika_bag(*args):
    return subprocess.run([sys.executable, "-m", "ucika_sim.cli.bag", *args], capture_output=True, text=True, timeout=600)


def timed_fit(bags, design, output):
    """``ucika-bag fit --json`` of ``bags``: (report, wall time [s]); exits with its error line if it fails."""
    started = time.monotonic()
    done = ucika_bag("fit", *bags, "--design", str(design), "--json", "-o", str(output))
    wall = time.monotonic() - started
    if done.returncode:
        sys.exit(done.stderr)
    return json.loads(done.stdout), wall


def print_against_truth(entries, truth):
    """One line per fitted coefficient: its error and whether its 95% interval holds the truth."""
    for name, entry in entries.items():
        value, (low, high) = entry["value"], entry["interval_95"]
        print(f"  {entry['symbol']:9s} truth {truth[name]:<6g} fitted {value:.4f} ({value / truth[name] - 1:+.1%}), 95% interval "
              f"{low:.4f} to {high:.4f} ({'holds' if low <= truth[name] <= high else 'misses'} the truth)")


def main():
    rng = np.random.default_rng(int(sys.argv[1]) if len(sys.argv) > 1 else 7)
    with tempfile.TemporaryDirectory() as root:
        root = pathlib.Path(root)
        bags = []
        for k, (amplitude, frequency) in enumerate(GAITS):
            t, x, y, theta, design = truth_trajectory(amplitude, frequency, 20.0)
            bags.append(str(write_swim_bag(root / f"gait{k}", t, x, y, theta, rng, design)))
        report, wall = timed_fit(bags, root / "gait0_design.json", root / "fit")
        print(f"3 gaits {GAITS}, 20 s each, noise {POSITION_NOISE_M * 1000:g} mm and {ANGLE_NOISE_RAD:g} rad: fitted in {wall:.1f} s "
              f"(the fit itself {report['elapsed_s']:.1f} s, {report['evaluations']} evaluations)")
        print_against_truth(report["coefficients"], TRUTH)
        print("  input spread", {n: round(e["input_spread"], 5) for n, e in report["coefficients"].items()})
        print(f"  reduced chi-square {report['residuals']['reduced_chi2']:.2f}; held out: {report['validation']}")
        print("  " + "\n  ".join(report["verdict"]))
        motor_bags = []
        for k, (amplitude, frequency) in enumerate(MOTOR_GAITS):
            t, x, y, theta, design, driver = motor_trajectory(amplitude, frequency, 20.0)
            motor_bags.append(str(write_swim_bag(root / f"motor{k}", t, x, y, theta, rng, design, driver)))
        report, wall = timed_fit(motor_bags, root / "motor0_design.json", root / "motor_fit")
        truth = {"torque_constant_nm_per_a": 0.011, **MOTOR_TRUTH}
        print(f"motor-driven tails, the same gaits, driver noise {CURRENT_NOISE_A} A, {VOLTAGE_NOISE_V} V, {TORQUE_NOISE_NM} N m: "
              f"fitted in {wall:.1f} s")
        print_against_truth({**report["coefficients"], **report["motor"]["coefficients"]}, {**TRUTH, **truth})
        t, x, y, theta, design = mismatched_trajectory(0.5, 1.5, 20.0, side_force_n=0.1)
        odd = write_swim_bag(root / "odd", t, x, y, theta, rng)
        report, _wall = timed_fit([str(odd)], root / "gait0_design.json", root / "odd_fit")
        print(f"a steady side force the model lacks (0.1 N, a cross-current): reduced chi-square {report['residuals']['reduced_chi2']:.1f}, "
              f"mismatch named: {report['residuals']['model_mismatch']}")


if __name__ == "__main__":
    main()
