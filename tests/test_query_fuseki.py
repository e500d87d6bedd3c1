"""The Fuseki launcher's server ends with the process that started it, even one killed by SIGKILL
(no ``__exit__``, no ``atexit`` runs), so a killed test run leaves no Java process behind."""

from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from bimloc.core.errors import BimlocError

# s: generous deadlines, a liveness check on a busy machine, not a speed target
START_DEADLINE = 240.0
END_DEADLINE = 60.0

# the launcher in a process of its own: start Fuseki, say the JVM's pid and folder, then wait
LAUNCHER = textwrap.dedent(
    """
    import sys, time
    from pathlib import Path
    from bimloc.query.fuseki import Fuseki
    f = Fuseki().start()
    Path(sys.argv[1]).write_text(f"{f.proc.pid} {f.dir}")
    time.sleep(3600)
    """
)


def _java_major() -> int | None:
    """The major version of the ``java`` on PATH (None where it does not say)."""
    done = subprocess.run(["java", "-version"], capture_output=True, text=True, timeout=60, check=False)
    m = re.search(r'version "(\d+)(?:\.(\d+))?', done.stderr + done.stdout)
    if m is None:
        return None
    major = int(m.group(1))
    return int(m.group(2) or 0) if major == 1 else major  # "1.8" is Java 8


def _started(pid: int) -> str | None:
    """The process's start time (clock ticks since boot, /proc/PID/stat field 22) while it runs;
    None once it ended (gone, or a zombie nobody reaped yet)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = stat[stat.rindex(")") + 2 :].split()  # after "pid (comm) "
    return None if fields[0] in ("Z", "X") else fields[19]


@pytest.fixture
def fuseki_ready() -> None:
    """Skip, saying why, where Fuseki cannot run here."""
    from bimloc.query.fuseki import fuseki_jar, missing_tools

    if not sys.platform.startswith("linux"):
        pytest.skip("the server is tied to its parent with prctl(PR_SET_PDEATHSIG), Linux only")
    if missing_tools():
        pytest.skip(f"Fuseki needs {' and '.join(missing_tools())} on PATH")
    major = _java_major()
    if major is None or major < 17:
        pytest.skip(f"Fuseki 5 needs Java 17 or newer, `java -version` says {major}")
    try:
        fuseki_jar()
    except BimlocError as e:
        pytest.skip(f"no Fuseki jar: {e}")


def test_fuseki_ends_when_its_launcher_is_killed(fuseki_ready: None, tmp_path: Path) -> None:
    said = tmp_path / "pid"
    launcher = subprocess.Popen(
        [sys.executable, "-c", LAUNCHER, str(said)], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE
    )
    java = started = folder = None
    try:
        deadline = time.monotonic() + START_DEADLINE
        while not said.is_file() or not said.read_text():
            if launcher.poll() is not None:
                pytest.fail(
                    f"the launcher exited with {launcher.returncode}: {launcher.stderr.read()[-2000:]}"
                )
            assert time.monotonic() < deadline, f"Fuseki did not start within {START_DEADLINE:g} s"
            time.sleep(0.2)
        pid, folder = said.read_text().split(" ", 1)
        java = int(pid)
        started = _started(java)
        assert started is not None, "the JVM the launcher reported is not running"
        launcher.send_signal(signal.SIGKILL)
        launcher.wait(timeout=30)
        deadline = time.monotonic() + END_DEADLINE
        while _started(java) == started and time.monotonic() < deadline:
            time.sleep(0.2)
        assert _started(java) != started, (
            f"the JVM {java} outlived its SIGKILLed launcher by {END_DEADLINE:g} s"
        )
    finally:
        if launcher.poll() is None:
            launcher.kill()
            launcher.wait()
        if java is not None and started is not None and _started(java) == started:
            os.kill(java, signal.SIGKILL)  # the orphan a failing run would leave
        if folder:
            shutil.rmtree(folder, ignore_errors=True)
        launcher.stderr.close()
