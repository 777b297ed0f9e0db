"""The README's quick tour, run as a newcomer would: its bash blocks in order, from a fresh folder.

The blocks are taken from the README itself (between "## Quick tour" and the next section), so the
tour cannot drift from what works. Only the paths change: the tour runs from the repository root,
the test from a temporary folder (its bags and run folders go there).
"""
import contextlib
import os
import pathlib
import re
import signal
import subprocess

import pytest

ROOT = pathlib.Path(__file__).resolve().parent.parent


def tour_script() -> str:
    readme = (ROOT / "README.md").read_text()
    section = readme.split("\n## Quick tour\n", 1)[1].split("\n## ", 1)[0]
    blocks = re.findall(r"```bash\n(.*?)```", section, flags=re.S)
    assert len(blocks) >= 4, "the quick tour lost its commands"
    script = "\n".join(blocks)
    script = script.replace("source scripts/env.sh", f"source {ROOT}/scripts/env.sh")
    return re.sub(r"(?m)^install/", f"{ROOT}/install/", script)


def test_the_tour_names_the_steps_a_newcomer_takes():
    script = tour_script()
    for command in ("source", "simulator", "tail_driver", "ucika-record", "ucika-bag analyse", "ucika-main", "ucika-urdf", "ucika-evaluate"):
        assert command in script, command


@pytest.mark.timeout(420)
def test_the_readme_quick_tour_runs(tmp_path):
    # In a session of its own, so that whatever the tour leaves running is stopped with it.
    proc = subprocess.Popen(["bash", "-c", tour_script()], cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)
    try:
        stdout, stderr = proc.communicate(timeout=400)
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
    done = subprocess.CompletedProcess(proc.args, proc.returncode, stdout, stderr)
    output = done.stdout + done.stderr
    assert "Traceback" not in output, output[-4000:]
    # Step 2: a whole bag of the live swim, analysed.
    assert (tmp_path / "swim" / "metadata.yaml").is_file(), output[-4000:]
    assert "mean steady speed" in done.stdout and "tail frequency" in done.stdout, output[-4000:]
    # Step 3: the main job's answer.
    summaries = list(tmp_path.glob("runs/*/summary.json"))
    assert len(summaries) == 1 and "ucika-main: best eta_electrical" in done.stdout, output[-4000:]
    # Steps 4 and 5: the URDF, and one episode as JSON.
    assert (tmp_path / "fish.urdf").read_text().startswith("<?xml")
    assert '"mean_speed"' in done.stdout
