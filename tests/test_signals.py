"""SIGTERM and SIGHUP stop every command as Ctrl-C does (v1: only ``run`` and ``demo`` caught
SIGTERM; SIGHUP, a closed terminal or ssh connection, killed a session without recording
why, its metadata left "running"), and output that the locale cannot encode is replaced
rather than a traceback after the work is done."""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

import experiment.cli as cli
from experiment.session.storage import read_journal

ROOT = Path(__file__).resolve().parent.parent
DEMO = str(ROOT / "protocols" / "demo.yaml")


def _parser_running(func):
    def build() -> argparse.ArgumentParser:
        p = argparse.ArgumentParser(prog="vibrotex")
        p.set_defaults(func=func)
        return p

    return build


@pytest.mark.parametrize("name", ["SIGTERM", "SIGHUP"])
def test_a_termination_signal_stops_a_command_as_ctrl_c(monkeypatch, capsys, tmp_path, name):
    signum = getattr(signal, name)
    reached = []

    def command(args):
        try:
            os.kill(os.getpid(), signum)
            time.sleep(2)  # the handler raises before this ends
            reached.append("after the signal")
        finally:
            reached.append("cleanup")
        return 0

    def fallback(signum, frame):  # where main installs nothing, the test process survives
        reached.append("fallback")

    monkeypatch.setattr(cli, "build_parser", _parser_running(command))
    original = signal.signal(signum, fallback)
    try:
        rc = cli.main([])
        assert signal.getsignal(signum) is fallback  # restored after the command
    finally:
        signal.signal(signum, original)
    assert reached == ["cleanup"]  # unwound through the command's own cleanup
    assert rc == 128 + signum
    assert capsys.readouterr().err == f"vibrotex: interrupted ({name})\n"


def test_an_ignored_hangup_stays_ignored(monkeypatch):
    seen = []
    monkeypatch.setattr(
        cli, "build_parser", _parser_running(lambda a: seen.append(signal.getsignal(signal.SIGHUP)))
    )
    previous = signal.signal(signal.SIGHUP, signal.SIG_IGN)  # as under nohup
    try:
        assert cli.main([]) == 0
        assert seen == [signal.SIG_IGN]
    finally:
        signal.signal(signal.SIGHUP, previous)


def test_unencodable_output_is_replaced_not_a_traceback(tmp_path):
    env = {**os.environ, "PYTHONIOENCODING": "latin-1"}
    code = (
        "import sys\nfrom experiment.cli import main\n"
        "sys.argv[0] = 'vibrotex'\n"
        "import experiment.cli as c, argparse\n"
        "def build():\n"
        "    p = argparse.ArgumentParser(prog='vibrotex')\n"
        "    p.set_defaults(func=lambda a: print('p = 0.01 \\u2020, 1.2 \\u00b1 0.3 \\u2264'))\n"
        "    return p\n"
        "c.build_parser = build\n"
        "sys.exit(main([]))\n"
    )
    r = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, env=env, cwd=ROOT, timeout=60
    )
    assert r.returncode == 0, r.stderr
    # redirected: written in UTF-8, nothing lost
    assert r.stdout.decode("utf-8") == "p = 0.01 \u2020, 1.2 \u00b1 0.3 \u2264\n"
    # on a terminal: what the locale cannot show is "?"
    import pty

    pid, fd = pty.fork()
    if pid == 0:
        os.chdir(ROOT)
        os.execve(sys.executable, [sys.executable, "-c", code], env)
    seen = b""
    while True:
        try:
            chunk = os.read(fd, 4096)
        except OSError:
            break
        if not chunk:
            break
        seen += chunk
    os.close(fd)
    _, status = os.waitpid(pid, 0)
    assert os.waitstatus_to_exitcode(status) == 0, seen
    assert seen.decode("latin-1").replace("\r\n", "\n") == "p = 0.01 ?, 1.2 \u00b1 0.3 ?\n"


def _session(tmp_path: Path, pid: str) -> tuple[list[str], Path]:
    """The command of a simulated demo session on the in-process emulator, and its CSV."""
    data = tmp_path / "data"
    cmd = [
        sys.executable, "-m", "experiment.cli", "run", DEMO, "--participant", pid,
        "--responses", "simulated", "--device", "loop://", "--data", str(data),
        "--cache-dir", str(tmp_path / "cache"), "--no-device-check", "--time-scale", "0.1",
    ]  # fmt: skip
    return cmd, data / "data" / f"study-demo_subject-{pid}_session-1_data.csv"


def _rows(path: Path) -> int:
    try:
        return max(0, path.read_bytes().count(b"\n") - 1)
    except FileNotFoundError:
        return 0


@pytest.mark.slow
def test_a_hangup_during_a_session_records_the_interruption(tmp_path):
    cmd, csv_path = _session(tmp_path, "H01")
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=ROOT)
    try:
        deadline = time.monotonic() + 120
        while _rows(csv_path) < 2:
            assert proc.poll() is None, proc.communicate()[1].decode()
            assert time.monotonic() < deadline, "the session did not progress"
            time.sleep(0.01)
        proc.send_signal(signal.SIGHUP)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 1, err.decode()  # an interrupted session, resumable
    assert b"Traceback" not in err
    meta = json.loads(
        csv_path.with_name(csv_path.name.replace("_data.csv", "_session.json")).read_text()
    )
    assert meta["status"] == "interrupted"
    events = [
        e.get("event")
        for e in read_journal(
            csv_path.with_name(csv_path.name.replace("_data.csv", "_journal.jsonl"))
        )
    ]
    assert "session_end" in events


def test_a_second_signal_does_not_break_the_cleanup_of_the_first(monkeypatch, capsys):
    # a hang-up signals the whole foreground group, and a shell may forward it again: the
    # second one landed in the cleanup the first had started (a session left "running")
    done = []

    def command(args):
        try:
            os.kill(os.getpid(), signal.SIGHUP)
            time.sleep(2)
        finally:
            during = (signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGHUP))
            os.kill(os.getpid(), signal.SIGTERM)  # arrives while cleaning up
            time.sleep(0.05)
            done.append(during)
        return 0

    monkeypatch.setattr(cli, "build_parser", _parser_running(command))
    original = {s: signal.getsignal(s) for s in (signal.SIGTERM, signal.SIGHUP)}
    assert cli.main([]) == 128 + signal.SIGHUP
    assert done == [(signal.SIG_IGN, signal.SIG_IGN)]  # the cleanup ran to its end
    assert {s: signal.getsignal(s) for s in original} == original  # and all is restored
    assert capsys.readouterr().err == "vibrotex: interrupted (SIGHUP)\n"


@pytest.mark.slow
def test_closing_the_terminal_of_a_session_records_the_interruption(tmp_path):
    # a real hang-up: the terminal goes away, every write to it fails (EIO); v1's message
    # to the experimenter then raised before the session's end was recorded ("running")
    import pty
    import select

    cmd, csv_path = _session(tmp_path, "T01")
    pid, fd = pty.fork()
    if pid == 0:  # the child: the session, on the pty as its terminal
        os.chdir(ROOT)
        os.execv(cmd[0], cmd)
    try:
        deadline = time.monotonic() + 120
        while _rows(csv_path) < 2:
            assert time.monotonic() < deadline, "the session did not progress"
            if select.select([fd], [], [], 0.05)[0]:
                try:
                    os.read(fd, 65536)
                except OSError:
                    break
    finally:
        os.close(fd)  # the terminal goes away: the kernel hangs the session up
    _, status = os.waitpid(pid, 0)
    assert os.waitstatus_to_exitcode(status) == 1  # interrupted, resumable
    meta_path = csv_path.with_name(csv_path.name.replace("_data.csv", "_session.json"))
    meta = json.loads(meta_path.read_text())
    assert meta["status"] == "interrupted" and meta["end_utc"]
    journal = csv_path.with_name(csv_path.name.replace("_data.csv", "_journal.jsonl"))
    assert [e.get("event") for e in read_journal(journal)][-2:] == ["abort", "session_end"]
