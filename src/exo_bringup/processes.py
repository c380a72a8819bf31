"""The processes of a graph run: each node started in a session of its own, stopped by
escalating signals, and the run's own stop signals recorded until it can act on them."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

STOP_GRACE = 5.0  # s between SIGINT and SIGTERM, and between SIGTERM and SIGKILL


class StopSignals:
    """While a run lasts, SIGINT and SIGTERM are only recorded; :meth:`check` raises
    KeyboardInterrupt(the signal's name) where the run can stop cleanly.

    Raised by a handler, KeyboardInterrupt lands at whatever bytecode the main thread
    runs, mostly code not written to be cut anywhere: inside rclpy's executor (in a
    message's ``__init__`` called from rclpy's C++ it comes out as a RuntimeError or a
    SystemError; in a ``__del__`` it is dropped), between the recorder's take and write
    (a sample missing from the bag), inside the bag writer (a damaged file), inside
    subprocess.Popen (a node started and never stopped). A second signal while the run
    stops is ignored. On leaving, a signal not yet acted on raises KeyboardInterrupt
    unless an error is on its way. A signal ignored when the run starts stays ignored
    (a background job of a script inherits SIGINT so, to be left alone by Ctrl-C in the
    terminal). Only the main thread can set handlers; elsewhere this records nothing.
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self):
        self.received: str | None = None
        self._saved: dict = {}

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            try:
                for signum in self.SIGNALS:
                    if signal.getsignal(signum) != signal.SIG_IGN:
                        self._saved[signum] = signal.signal(signum, self._record)
            except BaseException:  # a signal that came just before, under the old handler
                self._restore()
                raise
        return self

    def _record(self, signum, _frame) -> None:
        if self.received is None:
            self.received = signal.Signals(signum).name

    def check(self) -> None:
        if self.received is not None:
            raise KeyboardInterrupt(self.received)

    def _restore(self) -> None:
        # both signals held meanwhile: one arriving between the two restores would raise
        # under the first restored handler and leave the other one on _record
        held = signal.pthread_sigmask(signal.SIG_BLOCK, self.SIGNALS)
        try:
            for signum, handler in self._saved.items():
                signal.signal(signum, handler)
            self._saved = {}
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, held)

    def __exit__(self, exc_type, _exc, _tb) -> None:
        self._restore()
        if exc_type is None:
            self.check()


class NodeProcess:
    """One node of a run as a process of its own session, its output in ``log_dir/NAME.log``."""

    def __init__(self, name: str, module: str, params: list[Path], env: dict, log_dir: Path):
        self.name = name
        self.log_path = log_dir / f"{name}.log"
        self._log = open(self.log_path, "w", encoding="utf-8")
        args = [sys.executable, "-m", module, "--ros-args"]
        for path in params:
            args += ["--params-file", str(path)]
        self.process = subprocess.Popen(args, env=env, stdout=self._log,
                                        stderr=subprocess.STDOUT, start_new_session=True)

    def failure(self) -> str | None:
        """A one-line reason if the process has exited."""
        code = self.process.poll()
        if code is None:
            return None
        self._log.flush()
        lines = [line.strip() for line in self.log_path.read_text(errors="replace").splitlines()
                 if line.strip()]
        last = lines[-1] if lines else "no output"
        return f"{self.name} exited with status {code}: {last} (log: {self.log_path})"

    def close_log(self) -> None:
        self._log.close()


def stop_processes(children: list[NodeProcess], while_waiting=None) -> None:
    """SIGINT every node process, then SIGTERM, then SIGKILL, until none is left;
    ``while_waiting()`` is called every 20 ms meanwhile (a recorder's drain: what they
    publish on the way out is taken as it comes)."""
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
        alive = [c for c in children if c.process.poll() is None]
        if not alive:
            break
        for child in alive:
            try:
                os.killpg(child.process.pid, sig)
            except ProcessLookupError:
                pass
        deadline = time.monotonic() + STOP_GRACE
        while time.monotonic() < deadline and any(c.process.poll() is None for c in alive):
            if while_waiting is not None:
                while_waiting()
            time.sleep(0.02)
    for child in children:
        if child.process.poll() is None:
            child.process.wait()
        child.close_log()
