"""The --coordinator / --num-processes / --process-id flags and the supervisor that keeps
a failed distributed run to one line (tuning/store/distributed.py, docs/distributed.md).

JAX's distributed runtime reports what only it can see (two processes with one id, a
process that never arrives, one that dies mid-run) by aborting the process with a page of
C++ log. So ``wmr montecarlo`` / ``wmr tune`` with more than one process run their work in
a child process (the same command, marked by WMR_DISTRIBUTED_CHILD) and watch it: the
child's stdout passes through, its stderr too except the runtime's log lines, and

- a child that has not joined the run after ``timeout_s`` (+ start-up slack) is killed;
- a child that dies before joining: exit 2, one line (the runtime's reason, the flags to
  check);
- a child that dies after joining: exit 1, one line (another process died or stopped),
  or exit 2 after the child's own one-line error (then the runtime aborts at shutdown).
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import threading
import time

from tuning.store.distributed import CHILD_ENV, INITIALIZED_MARK  # stdlib only: no JAX here

STARTUP_SLACK_S = 60.0  # Python + JAX import on a loaded machine, before initialize
_LOG = re.compile(r"^([IWEF])\d{4} \d\d:\d\d:\d\d")
_NOISE = re.compile(
    r"^(\s+@ |\*\*\* |\[Gloo\] |RPC: |Barrier result|This suggests|"
    r"Proceeding with|The tasks have|(INTERNAL|UNAVAILABLE|ABORTED|"
    r"DEADLINE_EXCEEDED|INVALID_ARGUMENT|FAILED_PRECONDITION): |\d+$|$)"
)
PEER_DIED = "another process of the distributed run"  # tuning.store.distributed.peer_errors


def add_flags(p) -> None:
    p.add_argument(
        "--coordinator",
        default=None,
        metavar="HOST:PORT",
        help="process 0's address for a run of several processes "
        "(default: $JAX_COORDINATOR_ADDRESS)",
    )
    p.add_argument(
        "--num-processes",
        default=None,
        metavar="N",
        help="processes in the run (default: $JAX_NUM_PROCESSES, $SLURM_NTASKS, 1)",
    )
    p.add_argument(
        "--process-id",
        default=None,
        metavar="I",
        help="this process's id, 0..N-1 (default: $JAX_PROCESS_ID, $SLURM_PROCID)",
    )
    p.add_argument(
        "--dist-timeout",
        type=float,
        default=60.0,
        metavar="S",
        help="seconds to wait for the other processes to join (default: 60)",
    )


def start(args, command: str):
    """Before JAX starts: the run's Settings (one process: no supervisor), or the exit code
    of the supervised child when this is the supervising parent."""
    from tuning.store import distributed as D

    s = D.settings(args.coordinator, args.num_processes, args.process_id)
    if not 0 < args.dist_timeout < float("inf"):
        raise ValueError(
            f"--dist-timeout must be a positive number of seconds, got {args.dist_timeout}"
        )
    if s.num_processes > 1 and not os.environ.get(CHILD_ENV):
        return supervise(command, getattr(args, "_argv", sys.argv[1:]), args.dist_timeout)
    return D.initialize(s.coordinator, s.num_processes, s.process_id, timeout_s=args.dist_timeout)


def _reason(fatal: list[str]) -> str:
    text = " ".join(fatal)
    m = re.search(r"absl::Status: ([^\[]*)", text)
    reason = (m.group(1) if m else text).strip()
    return reason.split(". ")[0][:200] or "no reason given"


def supervise(command: str, argv: list, timeout_s: float) -> int:
    """Run ``python -m tuning ARGV`` as a child, pass its output on (without the runtime's
    log noise), and turn its end into this process's exit code and one error line."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "tuning", *argv],
        env=dict(os.environ, **{CHILD_ENV: "1"}),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        errors="replace",
    )
    state = {"joined": False, "error_line": 0, "fatal": []}
    threads = _pumps(proc, command, state)
    early = _wait(proc, command, state, timeout_s, threads[0])
    if early is not None:
        return early
    for t in threads:
        t.join(10)
    return _exit_code(command, proc.returncode, state)


def _pumps(proc, command: str, state: dict) -> tuple:
    """Threads passing the child's stdout and stderr on; stderr also sets ``state``
    (joined, the error line's kind, the runtime's fatal log lines)."""

    def pump_out():  # gloo announces its connections on stdout, which may be --json
        for line in proc.stdout:
            if not line.startswith("[Gloo] "):
                sys.stdout.write(line)
                sys.stdout.flush()

    def pump():
        for line in proc.stderr:
            if line.startswith(INITIALIZED_MARK):
                state["joined"] = True
                continue
            if _LOG.match(line):
                if line[0] == "F" or "UNAVAILABLE" in line or "heartbeat" in line:
                    state["fatal"].append(line.strip())
                continue
            if _NOISE.match(line):
                continue
            if line.startswith(f"wmr {command}: error:"):
                state["error_line"] = 1 if PEER_DIED in line else 2
            sys.stderr.write(line)
            sys.stderr.flush()

    threads = tuple(threading.Thread(target=f, daemon=True) for f in (pump, pump_out))
    for t in threads:
        t.start()
    return threads


def _wait(proc, command: str, state: dict, timeout_s: float, t_err) -> int | None:
    """Wait for the child; an exit code when it never joined in time (2) or on Ctrl-C
    (130), else None."""
    deadline = time.monotonic() + timeout_s + STARTUP_SLACK_S
    try:
        while proc.poll() is None:
            if not state["joined"] and time.monotonic() > deadline:
                proc.kill()
                proc.wait()
                t_err.join(5)
                print(
                    f"wmr {command}: error: did not join the distributed run within "
                    f"{timeout_s:g} s (+{STARTUP_SLACK_S:g} s start-up): check --coordinator, "
                    "--num-processes and --process-id",
                    file=sys.stderr,
                )
                return 2
            time.sleep(0.1)
    except KeyboardInterrupt:
        proc.send_signal(signal.SIGINT)
        proc.wait()
        return 130
    return None


def _exit_code(command: str, rc: int, state: dict) -> int:
    """The exit code for the child's return code ``rc``, with one error line when the
    runtime (not the command) ended it."""
    if rc >= 0:  # the child's own exit (its error line or traceback went through)
        return rc
    if rc == -signal.SIGTERM:
        return 128 + signal.SIGTERM
    why = _reason(state["fatal"]) if state["fatal"] else f"exit status {rc}"
    if not state["joined"]:
        print(
            f"wmr {command}: error: could not join the distributed run ({why}): check that "
            "--coordinator is process 0's address, that every process has the same "
            "--num-processes and a distinct --process-id",
            file=sys.stderr,
        )
        return 2
    if state["error_line"]:  # the child said why, then the runtime aborted at shutdown
        return state["error_line"]
    print(
        f"wmr {command}: error: the distributed run stopped: another process died or "
        f"stopped ({why})",
        file=sys.stderr,
    )
    return 1
