"""Progress of the long commands (aclfiber.progress.Status): a status line
rewritten in place on a terminal, nothing of it off a terminal or with
--quiet, the notes (start and summary) everywhere but with --quiet; and
`aclfiber prom` with its stderr on a pseudo-terminal shows the pose counter
to the last pose."""

import io
import os
import pty
import select
import subprocess
import sys

from fmus import FMU2, REPO, require

from aclfiber.progress import Status


class Terminal(io.StringIO):
    def isatty(self):
        return True


def test_status_on_a_terminal():
    out = Terminal()
    s = Status(stream=out)
    s.count(3, 4, "pose")
    assert (
        out.getvalue().startswith("\r\x1b[K[")
        and "pose 3/4" in out.getvalue()
        and "75%" in out.getvalue()
    )
    s.note("wrote 3 files")
    assert out.getvalue().endswith("\r\x1b[Kwrote 3 files\n")
    s("building: [ 50%] core")
    s.clear()
    assert out.getvalue().endswith("\r\x1b[K") and "[ 50%] core" in out.getvalue()


def test_status_off_a_terminal_and_quiet():
    out = io.StringIO()
    s = Status(stream=out)
    s("a step")
    s.count(1, 2, "sample")
    assert out.getvalue() == ""
    s.note("summary")
    assert out.getvalue() == "summary\n"
    quiet = Terminal()
    q = Status(quiet=True, stream=quiet)
    q.count(1, 2)
    q.note("summary")
    assert quiet.getvalue() == ""


def test_prom_shows_progress_on_a_terminal(tmp_path):
    require(FMU2)
    master, slave = pty.openpty()
    env = {**os.environ, "PYTHONPATH": str(REPO / "python")}
    cmd = [sys.executable, "-m", "aclfiber.cli", "prom", "--fmu", str(FMU2), "--no-plots"]
    proc = subprocess.Popen(
        cmd + ["--out", str(tmp_path / "o")], stdout=subprocess.DEVNULL, stderr=slave, env=env
    )
    os.close(slave)
    chunks = []
    while True:  # read as it comes: a full pty buffer would block the child
        ready, _, _ = select.select([master], [], [], 1.0)
        if ready:
            try:
                data = os.read(master, 65536)
            except OSError:  # the child closed its end
                break
            if not data:
                break
            chunks.append(data)
        elif proc.poll() is not None:
            break
    assert proc.wait(timeout=600) == 0
    os.close(master)
    text = b"".join(chunks).decode(errors="replace")
    assert "pose 251/251" in text and "100%" in text and "\r" in text, text[-500:]
    assert "wrote" in text
