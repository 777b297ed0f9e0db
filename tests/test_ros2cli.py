"""The installed packages driven by the real ROS 2 Jazzy ``ros2`` command line.

The wheels have no ``ros2``; its pure-Python sources are in
``../shared/ros2cli/`` beside the repository (see its README). The module
fixture installs them into a temporary prefix (never into ``.venv``; their
dependencies come from the venv, see requirements.txt) and the tests run
``ros2 run``, ``ros2 param``, ``ros2 topic hz`` and ``ros2 interface show`` the
way a ROS user types them. Without that copy the module is skipped, saying so.
"""

import os
import re
import signal
import subprocess
import sys
import tarfile
import time
from pathlib import Path

import pytest

import ros_helpers

REPO = Path(__file__).resolve().parents[1]


def _ros2cli_archive():
    """The copy of the ros2 command line: $UCIKA_ROS2CLI_ARCHIVE, else ``shared/ros2cli`` beside the
    repository or beside one of its parent folders (a clone may sit deeper than the workspace)."""
    if os.environ.get("UCIKA_ROS2CLI_ARCHIVE"):
        return Path(os.environ["UCIKA_ROS2CLI_ARCHIVE"])
    candidates = [folder / "shared" / "ros2cli" / "ros2cli-jazzy.tgz" for folder in REPO.parents]
    return next((path for path in candidates if path.is_file()), candidates[0])


ROS2CLI_ARCHIVE = _ros2cli_archive()
PACKAGES = ("rosidl_runtime_py", "ros2cli", "ros2pkg", "ros2run", "ros2topic", "ros2param", "ros2node",
            "ros2service", "ros2interface")
NODES = {("ucika_sim", "simulator"), ("ucika_sim", "tail_driver"), ("ucika_sim", "foxglove_bridge"),
         ("ucika_sim", "recorder"), ("ucika_optimiser", "optimiser")}

pytestmark = pytest.mark.timeout(600)


@pytest.fixture(scope="module")
def ros2(tmp_path_factory):
    """``ros2(*argv, timeout=...)`` -> CompletedProcess of the real ``ros2`` command."""
    if not ROS2CLI_ARCHIVE.is_file():
        pytest.skip(f"no copy of the ros2 command line at {ROS2CLI_ARCHIVE} (../shared/ros2cli from the repository)")
    prefix = tmp_path_factory.mktemp("ros2cli")
    with tarfile.open(ROS2CLI_ARCHIVE) as archive:
        archive.extractall(prefix / "src", filter="data")
    for package in PACKAGES:
        subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-index", "--no-deps", "--no-build-isolation",
                        "--prefix", str(prefix), str(prefix / "src" / package)],
                       check=True, capture_output=True, timeout=300)
    site = next(prefix.glob("lib/python3*/site-packages"))
    env = dict(os.environ)
    env["PATH"] = f"{prefix / 'bin'}{os.pathsep}{env['PATH']}"
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(site), env.get("PYTHONPATH")]))
    env["PYTHONUNBUFFERED"] = "1"

    def run(*argv, timeout=60):
        return subprocess.run(["ros2", *argv], env=env, capture_output=True, text=True, timeout=timeout)

    run.env = env
    yield run
    # a verb that spawned the ros2 daemon leaves it behind: stop it (a no-op when none runs)
    run("daemon", "stop", timeout=30)


def start(ros2, *argv):
    """``ros2 *argv`` in its own process group (Ctrl-C goes to ros2 run and its node alike)."""
    return subprocess.Popen(["ros2", *argv], env=ros2.env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)


def interrupt(process, timeout=60.0) -> tuple:
    """SIGINT to the process group, as Ctrl-C in a terminal; returns (exit code, output)."""
    os.killpg(process.pid, signal.SIGINT)
    try:
        output, _ = process.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(process.pid, signal.SIGKILL)
        output, _ = process.communicate()
        pytest.fail(f"{process.args} did not stop within {timeout} s of SIGINT:\n{output}")
    return process.returncode, output


def executables(ros2, package) -> list:
    result = ros2("pkg", "executables", package)
    assert result.returncode == 0, result.stderr
    return [line.split()[1] for line in result.stdout.splitlines() if line.startswith(package + " ")]


def test_ros2_run_starts_every_executable(ros2, ros_node, tmp_path):
    found = {(package, name) for package in ("ucika_sim", "ucika_optimiser") for name in executables(ros2, package)}
    assert NODES <= found
    assert {("ucika_optimiser", "ucika-bag"), ("ucika_sim", "ucika-evaluate")} <= found
    for package, name in sorted(found - NODES):
        result = ros2("run", package, name, "--help")
        assert result.returncode == 0 and "usage:" in result.stdout, (name, result.stdout, result.stderr)
    arguments = {"optimiser": ["-p", f"runs_root:={tmp_path}", "-p", "worker_wait_s:=120.0"],
                 "foxglove_bridge": ["-p", "port:=0"],  # any free port
                 "recorder": ["-p", f"output:={tmp_path / 'recording'}"]}
    for package, name in sorted(NODES):
        namespace = f"/cli_{name}_{os.getpid()}"
        process = start(ros2, "run", package, name, "--ros-args", "-r", f"__ns:={namespace}", *arguments.get(name, []))
        try:
            ros_helpers.wait_for_node(ros_node, name, namespace, timeout=60.0)
        except Exception:
            code, output = interrupt(process)
            pytest.fail(f"ros2 run {package} {name}: the node did not appear (exit {code}):\n{output}")
        code, output = interrupt(process)
        assert code == 0, f"ros2 run {package} {name} after Ctrl-C: exit {code}\n{output}"


@pytest.fixture(scope="module")
def simulator(ros2):
    """A simulator started by ``ros2 run`` in its own namespace; stopped at the end."""
    namespace = f"/cli_sim_{os.getpid()}"
    process = start(ros2, "run", "ucika_sim", "simulator", "--ros-args", "-r", f"__ns:={namespace}")
    deadline = time.monotonic() + 60
    node = f"{namespace}/simulator"
    while time.monotonic() < deadline:
        listed = ros2("node", "list", "--no-daemon")
        if node in listed.stdout.split():
            break
        time.sleep(0.5)
    else:
        code, output = interrupt(process)
        pytest.fail(f"the simulator did not appear (exit {code}):\n{output}")
    yield node
    code, output = interrupt(process)
    assert code == 0, output


def param(ros2, verb, node, *argv):
    """``ros2 param VERB`` without the daemon; the node's discovery may take more than the default 1 s on a busy machine."""
    return ros2("param", verb, "--no-daemon", "--timeout", "20", node, *argv)


def test_param_describe_shows_the_range_and_set_refuses_with_the_reason(ros2, simulator):
    described = param(ros2, "describe", simulator, "publish_rate_hz")
    assert described.returncode == 0, described.stderr
    text = described.stdout
    assert "Type: double" in text and "Min value: 1.0" in text and "Max value: 1000.0" in text

    refused = param(ros2, "set", simulator, "publish_rate_hz", "5000.0")
    assert "Setting parameter failed" in refused.stderr and "publish_rate_hz" in refused.stderr
    assert re.search(r"1(\.0)?\b.*1000", refused.stderr), refused.stderr  # the reason names the range
    wrong_type = param(ros2, "set", simulator, "publish_rate_hz", "fast")
    assert "Setting parameter failed" in wrong_type.stderr and wrong_type.stderr.count("\n") == 1
    read_only = param(ros2, "set", simulator, "clock_mode", "simulated")
    assert "Setting parameter failed" in read_only.stderr and "read" in read_only.stderr.lower()
    after = param(ros2, "get", simulator, "publish_rate_hz")
    assert "Double value is: 50.0" in after.stdout, after.stdout

    # an integer for a double parameter is taken, as ros2 param users type it
    taken = param(ros2, "set", simulator, "publish_rate_hz", "20")
    assert "Set parameter successful" in taken.stdout, taken.stdout + taken.stderr
    assert "Double value is: 20.0" in param(ros2, "get", simulator, "publish_rate_hz").stdout
    param(ros2, "set", simulator, "publish_rate_hz", "50.0")


def test_param_load_takes_back_the_simulators_own_dump(ros2, simulator, tmp_path):
    # Before: rotor_inertia_kg_m2 = 4e-06 came back from `ros2 param load` as the string '4e-06'
    # (ros2param passes each value through str() and YAML 1.1 reads 4e-06 as a string).
    dumped = param(ros2, "dump", simulator)
    assert dumped.returncode == 0, dumped.stderr
    (tmp_path / "simulator.yaml").write_text(dumped.stdout)
    assert "rotor_inertia_g_cm2: 40.0" in dumped.stdout
    loaded = param(ros2, "load", simulator, str(tmp_path / "simulator.yaml"))
    failed = [line for line in (loaded.stdout + loaded.stderr).splitlines() if "failed" in line]
    # what may not be set at run time is refused by name; nothing else
    assert failed and all("read-only parameter" in line for line in failed), failed


def test_topic_hz_measures_the_pose_rate(ros2, simulator):
    topic = simulator.rsplit("/", 1)[0] + "/pose"
    process = start(ros2, "topic", "hz", topic, "--window", "100")
    time.sleep(8.0)
    _code, output = interrupt(process)
    rates = [float(r) for r in re.findall(r"average rate: ([0-9.]+)", output)]
    assert rates, output
    assert rates[-1] == pytest.approx(50.0, rel=0.05), output


def interface_names():
    share = REPO / "src" / "ucika_msgs"
    return sorted(f"ucika_msgs/{path.parent.name}/{path.stem}" for path in [*share.glob("msg/*.msg"), *share.glob("srv/*.srv")])


def test_interface_show_of_every_ucika_msgs_type(ros2):
    listed = ros2("interface", "package", "ucika_msgs")
    assert listed.returncode == 0, listed.stderr
    assert sorted(listed.stdout.split()) == interface_names()
    for name in interface_names():
        shown = ros2("interface", "show", name)
        assert shown.returncode == 0, (name, shown.stderr)
        source = (REPO / "src" / f"{name}.{'msg' if '/msg/' in name else 'srv'}").read_text()
        # every field and constant of the definition is shown (nested types expanded below them)
        for line in source.splitlines():
            statement = line.split("#", 1)[0].strip()
            if statement:
                assert re.search(r"^\s*" + re.escape(" ".join(statement.split())), shown.stdout, re.M) or \
                    " ".join(statement.split()) in " ".join(shown.stdout.split()), (name, statement)
