"""Several cooperating processes through ``jax.distributed`` (docs/distributed.md).

``initialize(coordinator, num_processes, process_id)`` joins a run of N processes (flags or
the environment: JAX_COORDINATOR_ADDRESS, JAX_NUM_PROCESSES / SLURM_NTASKS, JAX_PROCESS_ID /
SLURM_PROCID, the SLURM ones only once a coordinator is named); with one process it does
nothing. After it, ``jax.devices()`` lists every process's devices, a Monte-Carlo study
shards its blocks over all of them and the tuner's training batch is one global array
(``shard_batch``). On CPU the collectives are gloo.

Failures are bounded in time. Before joining, the checkable mistakes become a one-line
``ValueError`` naming the flag: a malformed value, an id outside 0..N-1, process 0's port
already taken, a coordinator nobody answers on within ``timeout_s``; after joining, every
process compares the (N, id) each was given, so mismatched counts fail on all of them.
What only JAX's runtime detects (two processes with one id, a process dying later) makes
it abort the process (SIGABRT) after at most ``timeout_s`` or ``heartbeat_s``; the CLI runs
each process under a supervisor (tuning/cli/distributed.py) that turns this into one line.

The run directory is process 0's: ``run_dir`` enters it there only (lock, checks, writes)
and hands every process the same outcome; ``broadcast_bytes`` gives the others what process
0 read (finished chunks on --resume), so no other process needs to see the file system.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import re
import socket
import time

ENV_COORDINATOR = ("JAX_COORDINATOR_ADDRESS",)
ENV_NUM_PROCESSES = ("JAX_NUM_PROCESSES", "SLURM_NTASKS")
ENV_PROCESS_ID = ("JAX_PROCESS_ID", "SLURM_PROCID")
INITIALIZED_MARK = "wmr-distributed: joined"  # the CLI supervisor's cue on stderr
CHILD_ENV = "WMR_DISTRIBUTED_CHILD"  # set by the supervisor in its child
# how long a finished process waits at exit for the others (process 0 may still be writing
# a large study's outputs); a process that dies meanwhile is still caught by the heartbeat
SHUTDOWN_S = 3 * 3600


@dataclasses.dataclass(frozen=True)
class Settings:
    coordinator: str | None
    num_processes: int
    process_id: int

    @property
    def host_port(self) -> tuple[str, int]:
        host, _, port = self.coordinator.rpartition(":")
        return host.strip("[]"), int(port)


def _from_env(value, names, env, flag):
    if value is not None:
        return value, flag
    for n in names:
        if env.get(n, "").strip():
            return env[n].strip(), n
    return None, flag


def _as_int(v, source, lo, hi=None):
    try:
        i = int(v)
    except (TypeError, ValueError):
        raise ValueError(f"{source} must be an integer, got {v!r}") from None
    if isinstance(v, bool) or i < lo or (hi is not None and i > hi):
        rng = f">= {lo}" if hi is None else f"in {lo}..{hi}"
        raise ValueError(f"{source} must be {rng}, got {v!r}")
    return i


def settings(coordinator=None, num_processes=None, process_id=None, env=None) -> Settings:
    """The run's settings from the arguments, else the environment (validated)."""
    env = os.environ if env is None else env
    c, c_src = _from_env(coordinator, ENV_COORDINATOR, env, "--coordinator")
    # SLURM's task variables count only once a coordinator is named: a plain command
    # inside an allocation of several tasks stays one process
    slurm = c is not None
    n, n_src = _from_env(num_processes, ENV_NUM_PROCESSES[: 1 + slurm], env, "--num-processes")
    n = 1 if n is None else _as_int(n, n_src, 1)
    i, i_src = _from_env(process_id, ENV_PROCESS_ID[: 1 + slurm], env, "--process-id")
    if n == 1:
        if i is not None:
            _as_int(i, i_src, 0, 0)
        return Settings(c, 1, 0)
    if c is None:
        raise ValueError(
            f"--coordinator HOST:PORT (or {ENV_COORDINATOR[0]}) is needed for {n} processes"
        )
    host, sep, port = str(c).rpartition(":")
    if not sep or not host:
        raise ValueError(f"{c_src} must be HOST:PORT, got {c!r}")
    _as_int(port, f"{c_src} port", 1, 65535)
    if i is None:
        raise ValueError(f"--process-id (or {ENV_PROCESS_ID[0]}) is needed for {n} processes")
    return Settings(str(c), n, _as_int(i, i_src, 0, n - 1))


def _check_port_free(s: Settings) -> None:
    host, port = s.host_port
    with socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET) as sock:
        try:
            sock.bind(("", port))
        except OSError as e:
            raise ValueError(
                f"--coordinator {s.coordinator}: process 0 cannot listen on port "
                f"{port} ({e.strerror}; another run, or two processes with "
                "--process-id 0?)"
            ) from None


def _wait_for_coordinator(s: Settings, timeout_s: float) -> None:
    host, port = s.host_port
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            with socket.create_connection((host, port), timeout=min(2.0, timeout_s)):
                return
        except OSError as e:
            if time.monotonic() >= deadline:
                raise ValueError(
                    f"--coordinator {s.coordinator}: no coordinator answered within "
                    f"{timeout_s:g} s ({e.strerror or e}); is process 0 running "
                    "there?"
                ) from None
            time.sleep(0.2)


def initialize(
    coordinator=None,
    num_processes=None,
    process_id=None,
    *,
    timeout_s: float = 60,
    heartbeat_s: int = 30,
    env=None,
) -> Settings:
    """Join the run (see the module doc); returns its Settings. One process: nothing to do.

    Must run before anything touches JAX's devices (ValueError otherwise)."""
    s = settings(coordinator, num_processes, process_id, env)
    if s.num_processes == 1:
        return s
    import jax

    if jax.distributed.is_initialized():
        raise ValueError("jax.distributed is already initialized in this process")
    try:
        jax.config.update("jax_cpu_collectives_implementation", "gloo")
    except (AttributeError, ValueError):  # a JAX without the option
        pass
    deadline = time.monotonic() + timeout_s  # for both waits together
    if s.process_id == 0:
        _check_port_free(s)
    else:
        _wait_for_coordinator(s, timeout_s)
    left = max(1, int(round(deadline - time.monotonic())))
    try:
        jax.distributed.initialize(
            s.coordinator,
            s.num_processes,
            s.process_id,
            cluster_detection_method="deactivate",
            initialization_timeout=left,
            heartbeat_timeout_seconds=max(2, int(heartbeat_s)),
            shutdown_timeout_seconds=SHUTDOWN_S,
        )
    except RuntimeError as e:  # backend already started, or initialize called twice
        raise ValueError(f"jax.distributed: {str(e).splitlines()[0]}") from None
    _check_agreement(s)
    if env.get(CHILD_ENV) if env is not None else os.environ.get(CHILD_ENV):
        import sys

        print(INITIALIZED_MARK, file=sys.stderr, flush=True)  # the CLI supervisor's cue
    return s


def _check_agreement(s: Settings) -> None:
    """Every process was given the same N and a distinct id (JAX takes N from process 0)."""
    import jax
    import numpy as np
    from jax.experimental import multihost_utils

    mine = np.array([s.num_processes, s.process_id], np.int32)
    seen = np.asarray(multihost_utils.process_allgather(mine)).reshape(-1, 2)
    n_jax = jax.process_count()
    if (seen[:, 0] != n_jax).any() or sorted(seen[:, 1].tolist()) != list(range(n_jax)):
        raise ValueError(
            f"--num-processes: the processes disagree (num_processes, process_id) "
            f"= {[tuple(r) for r in seen.tolist()]}; the coordinator expects "
            f"{n_jax} processes with ids 0..{n_jax - 1}"
        )


# --------------------------------------------------------------------- sharing results
def broadcast_bytes(data: bytes | None) -> bytes | None:
    """Process 0's ``data`` (None allowed) on every process; the others pass anything."""
    import jax
    import numpy as np

    if jax.process_count() == 1:
        return data
    from jax.experimental import multihost_utils as mu

    mine = -1 if data is None else len(data)
    n = int(np.asarray(mu.broadcast_one_to_all(np.array([mine], np.int32)))[0])
    if n < 0:
        return None
    buf = np.frombuffer(data, np.uint8) if jax.process_index() == 0 else np.zeros(n, np.uint8)
    return np.asarray(mu.broadcast_one_to_all(buf), np.uint8).tobytes() if n else b""


def barrier(name: str) -> None:
    """Wait until every process gets here (several processes; else nothing)."""
    import jax

    if jax.process_count() > 1:
        from jax.experimental import multihost_utils

        multihost_utils.sync_global_devices(name)


def agree(error: BaseException | None) -> None:
    """Raise process 0's error (ValueError with its message) on every process."""
    import jax

    msg = None if error is None else (str(error) or type(error).__name__)
    if jax.process_count() > 1:
        got = broadcast_bytes(None if msg is None else msg.encode())
        msg = None if got is None else got.decode(errors="replace")
    if error is not None and jax.process_index() == 0:
        raise error
    if msg is not None:
        raise ValueError(msg)


@contextlib.contextmanager
def run_dir(make):
    """``with run_dir(lambda: RunDir(...)) as rd``: process 0 enters the run directory;
    the others get the same RunDir object un-entered (path and identity only) and raise
    process 0's error if it could not."""
    import jax

    if jax.process_count() == 1:
        with make() as rd:
            yield rd
        return
    rd = make()
    err = None
    if jax.process_index() == 0:
        try:
            rd.__enter__()
        except (ValueError, OSError) as e:
            err = e
    agree(err)
    try:
        yield rd
    finally:
        if jax.process_index() == 0:
            rd.__exit__(None, None, None)


# ------------------------------------------------------------------------ tuning batch
def shard_batch(batch, axis: str = "s"):
    """A batch (leaves with a leading scenario axis S) as global arrays sharded over all
    devices of all processes (P('s')), so jitted losses and gradients over it reduce
    across processes. Every process passes the same full batch. S must be a multiple of
    the number of devices."""
    import jax
    import numpy as np
    from jax.sharding import Mesh, NamedSharding
    from jax.sharding import PartitionSpec as P

    mesh = Mesh(np.array(jax.devices()), (axis,))
    n_dev = mesh.devices.size
    leaves = jax.tree_util.tree_leaves(batch)
    s = int(np.shape(leaves[0])[0])
    if s % n_dev:
        raise ValueError(
            f"Scenarios.n_train ({s}) must be a multiple of the number of devices "
            f"of all processes ({n_dev}) to shard the training batch"
        )
    shard = NamedSharding(mesh, P(axis))

    def put(x):
        x = np.asarray(x)
        return jax.make_array_from_callback(x.shape, shard, lambda idx: x[idx])

    return jax.tree_util.tree_map(put, batch)


_RUNTIME_STATUS = re.compile(
    r"^(UNKNOWN|UNAVAILABLE|ABORTED|DEADLINE_EXCEEDED|INTERNAL|CANCELLED): "
)


@contextlib.contextmanager
def peer_errors():
    """Turn a failed collective (a process of the run died) into a one-line ValueError.

    The runtime reports a dead peer as ``JaxRuntimeError`` (a heartbeat or barrier
    timeout) or, when the TCP connection of a collective is reset first, as a
    ``ValueError`` whose message is the runtime's status (``UNKNOWN: Gloo AllGather
    failed: ... Connection reset by peer``); our own ValueErrors pass through."""
    import jax

    try:
        yield
    except (jax.errors.JaxRuntimeError, ValueError) as e:
        text = str(e).strip()
        if jax.process_count() == 1 or (
            isinstance(e, ValueError) and not _RUNTIME_STATUS.match(text)
        ):
            raise
        first = text.splitlines()[0] if text else type(e).__name__
        raise ValueError(
            f"another process of the distributed run failed or died ({first})"
        ) from None
