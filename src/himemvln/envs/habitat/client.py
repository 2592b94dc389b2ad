"""How ``HabitatEnv`` reaches the simulator: in this process, or a sidecar over a local socket.

Both are a :class:`HabitatBackend`: ``call(op, **args) -> (result, buffers)`` with the
operations of :mod:`.sidecar`. :class:`LocalBackend` calls a :class:`~.sidecar.HabitatSession`
directly (habitat-sim >= 0.3.4 on this Python); :class:`SidecarClient` sends the same call over
a Unix socket or loopback TCP to ``sidecar.py`` running in the simulator's own Python, and
:func:`spawn_sidecar` starts one there and stops it with the client. The session code is the
same file in both, so an episode and seed give the same trajectory either way.
"""

from __future__ import annotations

import contextlib
import json
import logging
import mmap
import os
import select
import shutil
import socket
import subprocess
import sys
import tempfile
import time
import weakref
from collections.abc import Mapping
from pathlib import Path
from typing import IO, Any, Protocol

import numpy as np

from himemvln.envs.habitat import sidecar
from himemvln.errors import EnvError

log = logging.getLogger(__name__)

Buffers = dict[str, np.ndarray]
SIDECAR_PATH = Path(sidecar.__file__).resolve()
STARTUP_TIMEOUT_S = 120.0  # loading habitat_sim and its GL context takes seconds on a cold disk


class HabitatBackend(Protocol):
    """One simulator session, wherever it runs."""

    where: str  # for error messages: "in-process habitat-sim 0.3.4", "sidecar unix:///..."
    info: dict[str, Any]  # hello's answer: protocol, habitat_sim and numpy versions, python

    def call(self, op: str, **args: Any) -> tuple[dict[str, Any], Buffers]:
        """``(result, buffers)`` of one operation of :mod:`.sidecar`; the buffers may be
        read-only views valid until the next call (copy what you keep)."""
        ...

    def close(self) -> None: ...


class LocalBackend:
    """The session in this process (``import habitat_sim`` here)."""

    def __init__(self, habitat_sim: Any) -> None:
        self.session = sidecar.HabitatSession(habitat_sim)
        self.info: dict[str, Any] = self.session.op_hello()
        self.where = f"in-process habitat-sim {getattr(habitat_sim, '__version__', '?')}"
        self.compute_ms = 0.0  # the simulator's own time, summed over the calls

    def call(self, op: str, **args: Any) -> tuple[dict[str, Any], Buffers]:
        t0 = time.perf_counter()
        try:
            result, buffers = self.session.dispatch(op, args)
        except (RuntimeError, ValueError, KeyError, TypeError, IndexError) as exc:
            raise EnvError(f"{self.where}: {op} failed: {type(exc).__name__}: {exc}") from exc
        self.compute_ms += (time.perf_counter() - t0) * 1000.0
        return result, dict(buffers)

    def close(self) -> None:
        self.session.op_close()


class SidecarClient:
    """A connection to a running sidecar (``unix:///path`` or ``tcp://127.0.0.1:PORT``)."""

    def __init__(
        self,
        address: str,
        *,
        token: str | None = None,
        timeout_s: float | None = 600.0,
        process: subprocess.Popen[bytes] | None = None,
        log: IO[bytes] | None = None,
        shared_memory: bool | None = None,
    ) -> None:
        self.address = address
        self.where = f"habitat sidecar {address}"
        self._process = process
        self._log_file = log
        # time of the calls beyond the sidecar's own compute, and its parts: the request's and
        # the reply's way (each waits for its process to get a core) and the copy-out
        self.transport_ms = 0.0
        self.waits_ms = {"request": 0.0, "reply": 0.0, "copy": 0.0}
        self.compute_ms = 0.0  # the simulator's own time in the sidecar, summed
        try:
            kind, target = sidecar.parse_address(address)
        except ValueError as exc:
            raise EnvError(f"env.habitat_server: {exc}") from None
        # a Unix socket means the same machine and user: panoramas come through shared memory
        self._use_shm = kind == "unix" if shared_memory is None else shared_memory
        self._shm: mmap.mmap | None = None
        self._shm_path: str | None = None
        family = socket.AF_UNIX if kind == "unix" else socket.AF_INET
        if kind == "tcp" and ":" in target[0]:
            family = socket.AF_INET6
        self._sock = socket.socket(family, socket.SOCK_STREAM)
        self._sock.settimeout(timeout_s)
        try:
            self._sock.connect(target)
        except OSError as exc:
            self._sock.close()
            raise EnvError(
                f"cannot connect to the habitat sidecar at {address}: {exc}. Start it in the "
                f"habitat-sim environment with 'python sidecar.py --listen {address}' (see "
                "docs/habitat.md), or set env.habitat_python to let himemvln start one"
            ) from None
        if kind == "tcp":
            self._sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.info, _ = self.call("hello", token=token)
        if self.info.get("protocol") != sidecar.PROTOCOL:
            self.close()
            raise EnvError(
                f"{self.where} speaks protocol {self.info.get('protocol')}, this himemvln "
                f"{sidecar.PROTOCOL}: copy this version's sidecar.py "
                "('himemvln habitat-sidecar --print-path')"
            )
        self.where = f"habitat sidecar {address} (habitat-sim {self.info.get('habitat_sim')})"
        self._finalizer = weakref.finalize(self, _shutdown, self._sock, process, log)

    def call(self, op: str, **args: Any) -> tuple[dict[str, Any], Buffers]:
        if self._use_shm and op == "render":
            args = dict(args, shm=True)
        if self._use_shm and op == "batch":
            args = dict(
                args,
                calls=[
                    dict(c, args=dict(c.get("args") or {}, shm=True)) if c["op"] == "render" else c
                    for c in args["calls"]
                ],
            )
        t0, sent = time.perf_counter(), time.monotonic()
        try:
            json.dumps(args, allow_nan=False)  # a NaN must not take the connection down
        except (TypeError, ValueError) as exc:
            raise EnvError(
                f"{self.where}: {op}: the arguments are not strict JSON ({exc})"
            ) from None
        try:
            sidecar.send_message(self._sock, {"op": op, "args": args})
            header, buffers = sidecar.recv_message(self._sock)
            arrived = time.monotonic()
        except (OSError, EOFError, sidecar.ProtocolError) as exc:
            raise EnvError(
                f"{self.where}: {op}: the connection failed ({exc}){self._log()}"
            ) from None
        if not header.get("ok"):
            err = header.get("error") or {}
            raise EnvError(f"{self.where}: {op} failed: {err.get('type')}: {err.get('message')}")
        result = dict(header.get("result") or {})
        inner = result.get("results") if op == "batch" else None
        for part in [result, *(inner or [])]:
            if "shm" not in part:
                continue
            try:
                buffers.update(self._from_shared(part.pop("shm"), part.pop("shm_buffers")))
            except OSError as exc:  # same machine and user, so not expected: fall back
                log.warning(
                    "%s: cannot map its shared memory (%s): panoramas go by socket", self.where, exc
                )
                self._use_shm = False
                if op == "render":  # no side effects: ask again, by socket
                    return self.call(op, **{k: v for k, v in args.items() if k != "shm"})
                raise EnvError(
                    f"{self.where}: {op}: cannot map the sidecar's shared memory ({exc}); the "
                    "next calls send panoramas through the socket"
                ) from None
        round_trip_ms = (time.perf_counter() - t0) * 1000.0
        compute_ms = float(header.get("compute_ms") or 0.0)
        self.compute_ms += compute_ms
        self.transport_ms += round_trip_ms - compute_ms
        if "received" in header and "sent" in header:
            self.waits_ms["request"] += (float(header["received"]) - sent) * 1000.0
            self.waits_ms["reply"] += (arrived - float(header["sent"])) * 1000.0
            self.waits_ms["copy"] += (time.monotonic() - arrived) * 1000.0
        return result, buffers

    def _from_shared(self, info: dict[str, Any], layout: list[dict[str, Any]]) -> Buffers:
        """Read-only views of the arrays the sidecar wrote into its shared-memory file, valid
        until the next call (the file is mapped once, then unlinked: the mapping stays,
        nothing is left behind)."""
        path, size = str(info["path"]), int(info["size"])
        if self._shm is None or self._shm_path != path or len(self._shm) < size:
            fd = os.open(path, os.O_RDONLY)
            try:
                self._shm = mmap.mmap(fd, size, access=mmap.ACCESS_READ)
            finally:
                os.close(fd)
            self._shm_path = path
            with contextlib.suppress(FileNotFoundError):
                os.unlink(path)
        out: Buffers = {}
        for spec in layout:
            dtype = np.dtype(spec["dtype"])
            shape = tuple(int(d) for d in spec["shape"])
            count = int(np.prod(shape))
            view = np.frombuffer(self._shm, dtype=dtype, count=count, offset=int(spec["offset"]))
            out[str(spec["name"])] = view.reshape(shape)  # the next render overwrites it
        return out

    def _log(self) -> str:
        if self._process is None or self._log_file is None:
            return ""
        time.sleep(0.2)  # a sidecar that died mid-request is still writing its traceback
        tail = _tail(self._log_file)
        return f"; its stderr ends:\n{tail}" if tail.strip() else ""

    def close(self) -> None:
        finalizer = getattr(self, "_finalizer", None)
        if finalizer is not None:
            finalizer()
        else:
            _shutdown(self._sock, self._process, None)


def _tail(log: IO[bytes], chars: int = 2000) -> str:
    log.flush()
    log.seek(0)
    return log.read().decode("utf-8", "replace")[-chars:]


def _shutdown(
    sock: socket.socket, process: subprocess.Popen[bytes] | None, log: IO[bytes] | None
) -> None:
    """Close the connection; a sidecar this process started exits with it (``--once``)."""
    try:
        sock.close()
    finally:
        if process is not None:
            if process.stdin is not None:
                process.stdin.close()  # --watch-stdin: the sidecar exits even mid-request
            try:
                process.wait(timeout=10)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()
            if log is not None:
                log.close()


def spawn_sidecar(
    python: str,
    *,
    env: Mapping[str, str] | None = None,
    startup_timeout_s: float = STARTUP_TIMEOUT_S,
    shared_memory: bool = True,
) -> SidecarClient:
    """Start ``python sidecar.py`` on a fresh Unix socket and connect to it.

    The sidecar serves this client only and exits when it disconnects, or when this process
    dies (its stdin is a pipe from here). Its stderr goes to an unnamed temporary file, quoted
    in the error when it fails; the socket file goes once connected (the connection stays).
    """
    exe = Path(python).expanduser()
    if not exe.is_file() or not os.access(exe, os.X_OK):
        raise EnvError(
            f"env.habitat_python={python}: not an executable file; give the python of the "
            "environment habitat-sim is installed in, e.g. ~/miniconda3/envs/vlnce/bin/python"
        )
    folder = Path(tempfile.mkdtemp(prefix="himemvln-habitat-"))
    sock_path = folder / "sidecar.sock"
    address = f"unix://{sock_path}"
    cmd = [str(exe), str(SIDECAR_PATH), "--listen", address, "--once", "--watch-stdin"]
    stderr = tempfile.TemporaryFile()
    process = subprocess.Popen(
        cmd,
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=stderr,
        env=dict(os.environ if env is None else env),
    )
    try:
        line = _ready_line(process, startup_timeout_s)
        if not line.startswith("READY "):
            process.kill()
            process.wait()
            raise EnvError(
                f"env.habitat_python={python}: the habitat sidecar did not start (exit code "
                f"{process.returncode}); its stderr ends:\n{_tail(stderr)}\n"
                "Check that 'import habitat_sim' works in that python."
            )
        client = SidecarClient(address, process=process, log=stderr, shared_memory=shared_memory)
    except BaseException:
        if process.poll() is None:
            process.kill()
            process.wait()
        stderr.close()
        raise
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    log.info("habitat sidecar started: %s (pid %d)", address, process.pid)
    return client


def _ready_line(process: subprocess.Popen[bytes], timeout_s: float) -> str:
    """The sidecar's first stdout line ('READY <address>'), or '' if it exited or hung."""
    assert process.stdout is not None
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        ready, _, _ = select.select([process.stdout], [], [], 0.5)
        if ready:
            return process.stdout.readline().decode("utf-8", "replace").strip()
        if process.poll() is not None:
            return ""
    return ""


def local_backend() -> LocalBackend:
    """In-process habitat-sim, or MissingExtraError naming how to get it or use a sidecar."""
    from himemvln.errors import MissingExtraError

    try:
        habitat_sim = sidecar.import_habitat_sim()
    except ImportError as exc:
        raise MissingExtraError(
            "the Habitat environment (habitat-sim)",
            f"conda install -c conda-forge -c aihabitat-nightly habitat-sim headless (>= 0.3.4,"
            f" in this Python {sys.version_info[0]}.{sys.version_info[1]}), or run habitat-sim "
            "in its own Python with --set env.habitat_python=/path/to/env/bin/python "
            "(see docs/habitat.md)",
        ) from exc
    return LocalBackend(habitat_sim)


__all__ = [
    "SIDECAR_PATH",
    "HabitatBackend",
    "LocalBackend",
    "SidecarClient",
    "local_backend",
    "spawn_sidecar",
]
