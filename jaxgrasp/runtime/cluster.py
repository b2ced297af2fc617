"""Several processes of one program: JAX's distributed runtime (:func:`jax.distributed.initialize`)
started from a command line's flags, the processes' barriers, and who this process is.

A sweep run as P processes (several GPUs or hosts) solves its share of the points in each
and meets the others at named barriers of the runtime's key-value service; no collective
crosses the processes, so CPU-only machines need nothing beyond the runtime (gloo is
selected all the same, for programs that do reduce across processes).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import socket
import time
from typing import Any

BARRIER_TIMEOUT_S = 7 * 24 * 3600
"""s, how long a process waits at a barrier for the others (a long sweep's slowest share);
a process that dies is noticed sooner, by the runtime's heartbeats."""


class ClusterError(ValueError):
    """Inconsistent distributed flags, or a runtime that would not start (one line)."""


@dataclasses.dataclass(frozen=True)
class Cluster:
    """This process's place among the program's processes."""

    process_id: int = 0
    num_processes: int = 1
    coordinator: str | None = None
    """HOST:PORT of the runtime's coordinator (None: one process, no runtime)."""

    @property
    def lead(self) -> bool:
        """Process 0: prepares the output folder and writes the gathered results."""
        return self.process_id == 0

    def describe(self) -> dict:
        """This process for a provenance record: its index, the count, the coordinator, host and pid."""
        return {"process_id": self.process_id, "num_processes": self.num_processes, "coordinator": self.coordinator,
                "host": socket.gethostname(), "pid": os.getpid()}

    def barrier(self, name: str, timeout_s: float = BARRIER_TIMEOUT_S) -> None:
        """Wait until every process has reached the barrier ``name`` (nothing with one process)."""
        if self.num_processes > 1:
            _client(name).wait_at_barrier(f"jaxgrasp:{name}", int(timeout_s * 1000))

    def send(self, name: str, value: Any) -> None:
        """Publish ``value`` (JSON) under ``name`` for the other processes (nothing with one process)."""
        if self.num_processes > 1:
            _client(name).key_value_set(f"jaxgrasp:{name}", json.dumps(value))

    def receive(self, name: str, timeout_s: float = BARRIER_TIMEOUT_S) -> Any:
        """The value another process published under ``name``, waiting for it."""
        return json.loads(_client(name).blocking_key_value_get(f"jaxgrasp:{name}", int(timeout_s * 1000)))

    def arrive(self, name: str, error: str | None = None) -> None:
        """Tell the lead that this process reached ``name``, and how (``error``: why it failed)."""
        if self.num_processes > 1:
            _client(name).key_value_set(f"jaxgrasp:{name}/{self.process_id}", json.dumps({"error": error}))

    def wait_all(self, name: str, poll_s: float = 0.2) -> dict[int, str]:
        """The lead's wait until every process has :meth:`arrive` d at ``name``: {process: why}
        of those that failed (a process killed outright is noticed by the runtime's heartbeats,
        which end every process)."""
        if self.num_processes == 1:
            return {}
        client = _client(name)
        while True:
            got = dict(client.key_value_dir_get(f"jaxgrasp:{name}/"))
            if len(got) >= self.num_processes:
                errors = {int(k.rsplit("/", 1)[1]): json.loads(v)["error"] for k, v in got.items()}
                return {k: v for k, v in sorted(errors.items()) if v is not None}
            time.sleep(poll_s)


def _client(name: str):
    """The distributed runtime's client (:class:`ClusterError` before :func:`initialize`)."""
    from jax._src import distributed

    client = distributed.global_state.client
    if client is None:
        raise ClusterError(f"{name}: the distributed runtime is not initialised")
    return client


SINGLE = Cluster()
"""One process (no distributed runtime)."""


def add_arguments(ap: argparse.ArgumentParser) -> None:
    """``--distributed`` (the cluster detected: SLURM, Open MPI, ...) or ``--coordinator HOST:PORT
    --num-processes P --process-id I`` (given explicitly)."""
    g = ap.add_argument_group("several processes (jax.distributed)")
    g.add_argument("--distributed", action="store_true",
                   help="run as one of several processes, the cluster detected by jax.distributed (SLURM, Open MPI)")
    g.add_argument("--coordinator", metavar="HOST:PORT", help="the coordinator's address (process 0's host)")
    g.add_argument("--num-processes", type=int, metavar="P", help="processes in all")
    g.add_argument("--process-id", type=int, metavar="I", help="this process's index, 0 .. P-1")


class _Flags(argparse.ArgumentParser):
    def error(self, message: str):
        raise ClusterError(message)


def parse_known(argv: list[str]) -> argparse.Namespace:
    """The distributed flags of a command line, the rest left alone: what :func:`initialize`
    needs before the command's own modules are imported (some make JAX arrays on import,
    which starts the back end, after which the runtime can no longer be initialised)."""
    ap = _Flags(add_help=False)
    add_arguments(ap)
    return ap.parse_known_args(argv)[0]


def _explicit(args: argparse.Namespace) -> tuple[str, int, int] | None:
    given = [args.coordinator is not None, args.num_processes is not None, args.process_id is not None]
    if not any(given):
        return None
    if not all(given):
        raise ClusterError("--coordinator, --num-processes and --process-id go together (or --distributed alone, "
                           "to detect the cluster)")
    host, sep, port = args.coordinator.rpartition(":")
    if not sep or not host or not port.isdigit():
        raise ClusterError(f"--coordinator {args.coordinator}: expected HOST:PORT")
    if args.num_processes < 1:
        raise ClusterError(f"--num-processes {args.num_processes}: must be >= 1")
    if not 0 <= args.process_id < args.num_processes:
        raise ClusterError(f"--process-id {args.process_id}: must be in 0 .. {args.num_processes - 1}")
    return args.coordinator, args.num_processes, args.process_id


def wanted(args: argparse.Namespace) -> bool:
    """Whether the flags ask for several processes (:class:`ClusterError` for an inconsistent set)."""
    return bool(getattr(args, "distributed", False)) or _explicit(args) is not None


def initialize(args: argparse.Namespace) -> Cluster:
    """Start JAX's distributed runtime as the flags say (before any JAX computation), or
    :data:`SINGLE` when they ask for one process."""
    explicit = _explicit(args)
    if explicit is None and not getattr(args, "distributed", False):
        return SINGLE
    import jax

    # cross-process collectives of CPU devices need gloo (XLA's default CPU client has none)
    jax.config.update("jax_cpu_collectives_implementation", "gloo")
    try:
        if explicit is None:
            jax.distributed.initialize()
        else:
            jax.distributed.initialize(coordinator_address=explicit[0], num_processes=explicit[1],
                                       process_id=explicit[2])
    except (RuntimeError, ValueError) as exc:
        raise ClusterError(f"jax.distributed.initialize: {' '.join(str(exc).split())}") from None
    from jax._src import distributed

    st = distributed.global_state
    return Cluster(process_id=int(jax.process_index()), num_processes=int(jax.process_count()),
                   coordinator=st.coordinator_address)


__all__ = ["BARRIER_TIMEOUT_S", "SINGLE", "Cluster", "ClusterError", "add_arguments", "initialize", "parse_known",
           "wanted"]
