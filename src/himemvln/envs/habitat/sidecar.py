"""The habitat sidecar: habitat-sim's side of ``HabitatEnv``, runnable in the simulator's Python.

This one file needs only Python >= 3.6, the standard library, numpy and habitat_sim, so it
runs inside the environment habitat-sim already lives in (VLN-CE's conda env with 0.1.7 on
Python 3.6-3.8, or a 0.2 / 0.3 one) while himemvln runs in its own Python >= 3.10. Copy it
there (``himemvln habitat-sidecar --print-path``) and start it::

    python sidecar.py --listen unix:///tmp/habitat.sock
    HIMEMVLN_HABITAT_TOKEN=secret python sidecar.py --listen tcp://127.0.0.1:7788

In-process mode (habitat-sim >= 0.3.4 on Python >= 3.10) imports this module and calls the
same :class:`HabitatSession`, so both modes run the same simulator code.

Operations (``op``; arguments and results are JSON, arrays travel as raw buffers):

* ``hello {token?}`` -> versions; over TCP the first message, and the token must match;
* ``open_scene {scene, sensors, agent, allow_sliding, gpu_device_id, scene_dataset_config,
  category_mapping}`` -> ``{reconfigured, objects}``: builds the configuration in the API of
  the installed version and switches scenes with ``Simulator.reconfigure`` (the simulator is
  created once); ``objects`` are the semantic annotations as plain records;
* ``seed {seed}``; ``place {position, rotation}`` -> the agent's state and whether the
  position is on the navmesh (``navigable``, ``snapped``), without moving it there;
* ``set_rotation {rotation}`` -> state (position kept: the turn of a MoveTo);
* ``forward {steps, goals}`` -> one ``position``, ``collided`` and ``distance`` (geodesic
  to the nearest goal, ``null`` when no path) per ``move_forward`` step;
* ``batch {calls: [{op, args}, ...]}`` -> ``{results: [...]}`` and every call's buffers:
  several operations in one round trip (``HabitatEnv`` sends a decision step as one);
* ``is_navigable {points, max_y_delta}`` -> ``{navigable: [bool, ...]}``, one per point:
  ``pathfinder.is_navigable`` (a navmesh polygon under the point, within ``max_y_delta`` of
  its height);
* ``distance {position, goals}``; ``state``; ``render {shm?}`` -> buffers ``rgb`` uint8
  ``[12, H, W, 3]`` (alpha dropped), ``depth`` float32 ``[12, H, W]`` metres as rendered,
  ``semantic`` uint32 ``[12, H, W]`` when the rig has semantic cameras; with ``shm`` (a
  client on the same machine) the same arrays are written into a shared-memory file instead
  and the result gives ``shm {path, size}`` and ``shm_buffers`` (the buffer entries plus
  each one's byte ``offset``), so 5 MB of panorama does not squeeze through the socket's
  small kernel buffer; the client maps the file (and unlinks it) once; ``close``.

Wire format (both directions; never pickle): a 4-byte big-endian length, a UTF-8 JSON header
of that length, then the raw little-endian C-order bytes of each array the header lists under
``buffers`` (``[{"name", "dtype", "shape"}]``, in order; sizes follow from dtype and shape).
A request header is ``{"op": ..., "args": {...}}``; a reply is ``{"ok": true, "result":
{...}, "compute_ms": t, "received": t0, "sent": t1, "buffers": [...]}`` (``t``: the
operation's own time in the sidecar; ``t0``, ``t1``: ``time.monotonic()`` when the request
arrived and the reply left) or ``{"ok": false, "error": {"type", "message"}}``.
"""

import argparse
import hmac
import json
import math
import mmap
import os
import socket
import struct
import sys
import tempfile
import threading
import time

import numpy as np

PROTOCOL = 1
TOKEN_ENV = "HIMEMVLN_HABITAT_TOKEN"
FORWARD_ACTION = "move_forward"
MAX_HEADER = 16 * 1024 * 1024  # a header is a few kB; anything larger is not this protocol
MAX_BUFFER = 1 << 31
DTYPES = ("uint8", "uint16", "int32", "uint32", "float32", "float64")
_LENGTH = struct.Struct(">I")


class ProtocolError(Exception):
    """A message that does not follow the wire format."""


# -- wire format ----------------------------------------------------------------------------


def send_message(sock, header, buffers=None):
    """Send one message: ``header`` (a JSON-able dict) and ``buffers`` ``{name: ndarray}``."""
    arrays = []
    specs = []
    for name, array in (buffers or {}).items():
        a = np.ascontiguousarray(array)
        dtype = a.dtype.newbyteorder("<") if a.dtype.byteorder == ">" else a.dtype
        if dtype.name not in DTYPES:
            raise ProtocolError(f"buffer {name!r}: dtype {dtype} is not one of {DTYPES}")
        a = a.astype(dtype.newbyteorder("<"), copy=False)
        specs.append({"name": name, "dtype": dtype.name, "shape": list(a.shape)})
        arrays.append(a)
    header = dict(header, buffers=specs)
    blob = json.dumps(header, allow_nan=False, separators=(",", ":")).encode("utf-8")
    sock.sendall(_LENGTH.pack(len(blob)) + blob)
    for a in arrays:
        if a.nbytes:
            sock.sendall(a.data.cast("B"))


def _recv_exact(sock, n):
    buf = bytearray(n)
    view = memoryview(buf)
    got = 0
    while got < n:
        k = sock.recv_into(view[got:], n - got)
        if k == 0:
            raise EOFError(f"the connection closed after {got} of {n} bytes")
        got += k
    return buf


def recv_message(sock):
    """``(header, {name: ndarray})`` of the next message; EOFError when the peer closed."""
    head = sock.recv(_LENGTH.size, socket.MSG_WAITALL)
    if not head:
        raise EOFError("the connection closed")
    if len(head) < _LENGTH.size:
        head = bytes(head) + bytes(_recv_exact(sock, _LENGTH.size - len(head)))
    (length,) = _LENGTH.unpack(head)
    if length > MAX_HEADER:
        raise ProtocolError(f"header of {length} bytes (at most {MAX_HEADER}): not this protocol")
    try:
        header = json.loads(bytes(_recv_exact(sock, length)).decode("utf-8"))
    except ValueError as exc:
        raise ProtocolError(f"the header is not UTF-8 JSON: {exc}") from None
    if not isinstance(header, dict):
        raise ProtocolError("the header must be a JSON object")
    buffers = {}
    for spec in header.pop("buffers", None) or []:
        try:
            name, dtype, shape = spec["name"], np.dtype(spec["dtype"]), tuple(spec["shape"])
        except (KeyError, TypeError) as exc:
            raise ProtocolError(f"bad buffer entry {spec!r}: {exc}") from None
        if dtype.name not in DTYPES or not all(isinstance(d, int) and d >= 0 for d in shape):
            raise ProtocolError(f"bad buffer entry {spec!r}")
        nbytes = int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
        if nbytes > MAX_BUFFER:
            raise ProtocolError(f"buffer {name!r} of {nbytes} bytes is too large")
        raw = _recv_exact(sock, nbytes)
        buffers[name] = np.frombuffer(raw, dtype=dtype.newbyteorder("<")).reshape(shape)
    return header, buffers


# -- the simulator side ---------------------------------------------------------------------


def import_habitat_sim():
    import habitat_sim

    return habitat_sim


def api_of(habitat_sim):
    """``"0.1"`` (``SensorSpec`` + ``parameters["hfov"]``) or ``"0.2+"`` (CameraSensorSpec)."""
    return "0.2+" if hasattr(habitat_sim, "CameraSensorSpec") else "0.1"


def camera_spec(habitat_sim, sensor):
    """The simulator's spec for one camera of the rig (``sensor``: a dict, see open_scene)."""
    kinds = {"rgb": "COLOR", "depth": "DEPTH", "semantic": "SEMANTIC"}
    modern = api_of(habitat_sim) == "0.2+"
    spec = habitat_sim.CameraSensorSpec() if modern else habitat_sim.SensorSpec()
    spec.uuid = str(sensor["uuid"])
    spec.sensor_type = getattr(habitat_sim.SensorType, kinds[sensor["kind"]])
    spec.resolution = [int(v) for v in sensor["resolution"]]
    spec.position = [float(v) for v in sensor["position"]]
    spec.orientation = [float(v) for v in sensor["orientation"]]
    if modern:
        spec.hfov = float(sensor["hfov_deg"])
        spec.sensor_subtype = habitat_sim.SensorSubType.PINHOLE
    else:  # 0.1.7 reads the field of view from its string parameters
        spec.parameters["hfov"] = str(float(sensor["hfov_deg"]))
    if sensor["kind"] != "rgb":
        spec.channels = 1
    return spec


def build_configuration(habitat_sim, args):
    """``habitat_sim.Configuration`` for one scene and the rig (``args`` of open_scene)."""
    sim_cfg = habitat_sim.SimulatorConfiguration()
    sim_cfg.scene_id = str(args["scene"])
    dataset = args.get("scene_dataset_config")
    if dataset:
        if api_of(habitat_sim) != "0.2+":
            raise ValueError(
                "habitat-sim {} has no scene dataset configs (they came with 0.2.0): drop "
                "env.scene_dataset_config".format(getattr(habitat_sim, "__version__", "?"))
            )
        sim_cfg.scene_dataset_config_file = str(dataset)
    sim_cfg.allow_sliding = bool(args.get("allow_sliding", True))
    sim_cfg.gpu_device_id = int(args.get("gpu_device_id", 0))
    agent = args["agent"]
    agent_cfg = habitat_sim.agent.AgentConfiguration()
    agent_cfg.radius = float(agent["radius"])
    agent_cfg.height = float(agent["height"])
    agent_cfg.sensor_specifications = [camera_spec(habitat_sim, s) for s in args["sensors"]]
    agent_cfg.action_space = {
        FORWARD_ACTION: habitat_sim.agent.ActionSpec(
            FORWARD_ACTION, habitat_sim.agent.ActuationSpec(amount=float(agent["forward_step"]))
        ),
    }
    return habitat_sim.Configuration(sim_cfg, [agent_cfg])


def semantic_object_records(objects, mapping="mpcat40"):
    """The semantic annotations as plain records ``{semantic_id, id, category, region}``.

    ``semantic_id`` is habitat-sim >= 0.2's; 0.1.7 has only ``id`` (``"level_region_object"``
    for Matterport). ``category`` is ``category.name(mapping)`` (``name()`` where the binding
    takes no mapping), ``region`` the region category's name; missing parts are ``None``.
    """
    records = []
    for obj in objects:
        if obj is None:  # habitat-sim lists holes as None
            continue
        sid = getattr(obj, "semantic_id", None)
        records.append(
            {
                "semantic_id": sid if isinstance(sid, int) and not isinstance(sid, bool) else None,
                "id": None if getattr(obj, "id", None) is None else str(obj.id),
                "category": _category_name(getattr(obj, "category", None), mapping),
                "region": _region_name(obj),
            }
        )
    return records


def _category_name(category, mapping):
    if category is None:
        return None
    try:
        name = category.name(mapping)
    except TypeError:  # bindings whose name() takes no mapping (HM3D, Replica)
        name = category.name()
    if not name and mapping == "raw":
        return _category_name(category, "mpcat40")
    return str(name) if name else None


def _region_name(obj):
    region = getattr(obj, "region", None)
    category = getattr(region, "category", None) if region is not None else None
    if category is None:
        return None
    try:
        return str(category.name())
    except Exception:  # noqa: BLE001 - a region without a category binding has no room
        return None


def _vec(v):
    return [float(x) for x in np.asarray(v, dtype=np.float64).reshape(-1)[:3]]


def _xyzw(rotation):
    """``[x, y, z, w]`` of a numpy-quaternion or of a 4-sequence in that order."""
    if hasattr(rotation, "w") and hasattr(rotation, "x"):
        return [float(rotation.x), float(rotation.y), float(rotation.z), float(rotation.w)]
    q = [float(v) for v in rotation]
    if len(q) != 4:
        raise ValueError(f"expected a quaternion [x, y, z, w], got {rotation!r}")
    return q


def _finite_or_none(d):
    return d if math.isfinite(d) else None


class HabitatSession:
    """One simulator and its agent; every operation of the protocol is a method ``op_*``."""

    def __init__(self, habitat_sim=None):
        self.hs = habitat_sim if habitat_sim is not None else import_habitat_sim()
        self.sim = None
        self.scene = None
        self.sensors = []
        self._shm = None
        self._shm_path = None

    def dispatch(self, op, args):
        """``(result, buffers)`` of one operation."""
        method = getattr(self, "op_" + str(op), None)
        if method is None:
            raise ValueError(f"unknown operation {op!r}")
        out = method(**(args or {}))
        return out if isinstance(out, tuple) else (out, {})

    def op_batch(self, calls):
        """Several operations in one round trip (a decision step: turn, forward, render):
        ``{results: [...]}`` in order, and the buffers of all of them."""
        results, buffers = [], {}
        for call in calls:
            result, more = self.dispatch(call["op"], call.get("args") or {})
            results.append(result)
            buffers.update(more)
        return {"results": results}, buffers

    def op_hello(self, token=None):
        return {
            "protocol": PROTOCOL,
            "habitat_sim": getattr(self.hs, "__version__", "unknown"),
            "api": api_of(self.hs),
            "python": ".".join(str(v) for v in sys.version_info[:3]),
            "numpy": np.__version__,
        }

    def op_open_scene(
        self,
        scene,
        sensors,
        agent,
        allow_sliding=True,
        gpu_device_id=0,
        scene_dataset_config=None,
        category_mapping="mpcat40",
    ):
        cfg = build_configuration(
            self.hs,
            {
                "scene": scene,
                "sensors": sensors,
                "agent": agent,
                "allow_sliding": allow_sliding,
                "gpu_device_id": gpu_device_id,
                "scene_dataset_config": scene_dataset_config,
            },
        )
        reconfigured = False
        if self.sim is not None and hasattr(self.sim, "reconfigure"):
            self.sim.reconfigure(cfg)  # habitat-lab's way: keeps the GL context
            reconfigured = True
        else:
            self.op_close()
            self.sim = self.hs.Simulator(cfg)
        self.scene = scene
        self.sensors = list(sensors)
        objects = getattr(getattr(self.sim, "semantic_scene", None), "objects", None) or []
        return {
            "reconfigured": reconfigured,
            "objects": semantic_object_records(objects, category_mapping),
        }

    def _sim(self):
        if self.sim is None:
            raise RuntimeError("no scene is open: call open_scene first")
        return self.sim

    def _agent(self):
        return self._sim().get_agent(0)

    def op_seed(self, seed):
        self._sim().seed(int(seed))
        return {}

    def op_state(self):
        state = self._agent().get_state()
        return {"position": _vec(state.position), "rotation": _xyzw(state.rotation)}

    def _set_state(self, position, rotation):
        agent = self._agent()
        state = agent.get_state()
        state.position = np.asarray(position, dtype=np.float32)
        state.rotation = [float(v) for v in rotation]
        state.sensor_states = {}  # the sensors follow the body, as habitat-lab sets it
        agent.set_state(state, True)

    def op_place(self, position, rotation):
        pathfinder = self._sim().pathfinder
        point = np.asarray(position, dtype=np.float32)
        navigable = bool(pathfinder.is_navigable(point))
        snapped = np.asarray(pathfinder.snap_point(point), dtype=np.float64)
        self._set_state(position, rotation)
        out = self.op_state()
        out["navigable"] = navigable
        out["snapped"] = _vec(snapped) if np.isfinite(snapped).all() else None
        return out

    def op_set_rotation(self, rotation):
        state = self.op_state()
        self._set_state(state["position"], rotation)
        return self.op_state()

    def op_forward(self, steps, goals):
        agent = self._agent()
        positions, collided, distances = [], [], []
        for _ in range(int(steps)):
            collided.append(bool(agent.act(FORWARD_ACTION)))
            p = _vec(agent.get_state().position)
            positions.append(p)
            distances.append(_finite_or_none(self._geodesic(p, goals)))
        return {"positions": positions, "collided": collided, "distances": distances}

    def op_is_navigable(self, points, max_y_delta=0.5):
        """Whether the agent may stand at each point: the pathfinder's own test (0.5 m is
        habitat-sim's default ``max_y_delta``)."""
        pathfinder = self._sim().pathfinder
        navigable = []
        for point in points:
            p = np.asarray(point, dtype=np.float32).reshape(3)
            navigable.append(bool(pathfinder.is_navigable(p, max_y_delta=float(max_y_delta))))
        return {"navigable": navigable}

    def op_distance(self, position, goals):
        return {"distance": _finite_or_none(self._geodesic(position, goals))}

    def _geodesic(self, position, goals):
        """Shortest path on the navmesh to the nearest goal; inf when none is reachable."""
        best = math.inf
        for goal in goals:
            path = self.hs.ShortestPath()
            path.requested_start = np.asarray(position, dtype=np.float32)
            path.requested_end = np.asarray(goal, dtype=np.float32)
            found = self._sim().pathfinder.find_path(path)
            d = float(path.geodesic_distance)
            if found and math.isfinite(d):
                best = min(best, d)
        return best

    def op_render(self, shm=False):
        """The rig's views stacked per kind: as buffers on the socket, or (``shm``) written
        into a shared-memory file whose path and layout the result gives."""
        obs = self._sim().get_sensor_observations()
        stacks = []
        for kind in ("rgb", "depth", "semantic"):
            uuids = [s["uuid"] for s in self.sensors if s["kind"] == kind]
            if not uuids:
                continue
            missing = [u for u in uuids if u not in obs]
            if missing:
                raise RuntimeError(f"the simulator returned no {missing} (got {sorted(obs)})")
            views = [np.asarray(obs[u]) for u in uuids]
            if kind == "rgb":
                views = [v[..., :3] for v in views]  # RGBA: the alpha channel is constant
            elif views[0].ndim == 3:
                views = [v[..., 0] for v in views]
            scalar = {"rgb": np.uint8, "depth": np.float32, "semantic": np.uint32}[kind]
            stacks.append((kind, np.dtype(scalar), views))
        if not shm:
            return {}, {
                kind: np.stack(views).astype(dtype, copy=False) for kind, dtype, views in stacks
            }
        layout, offset = [], 0
        for kind, dtype, views in stacks:
            shape = [len(views)] + list(views[0].shape)
            layout.append({"name": kind, "dtype": dtype.name, "shape": shape, "offset": offset})
            nbytes = int(np.prod(shape)) * dtype.itemsize
            offset += (nbytes + 63) // 64 * 64  # each buffer 64-byte aligned
        region = self._shared(offset)
        for k, (_, dtype, views) in enumerate(stacks):
            spec = layout[k]
            out = np.ndarray(spec["shape"], dtype, buffer=region, offset=spec["offset"])
            for i, v in enumerate(views):
                out[i] = v  # one copy, as np.stack would make
        return {"shm": {"path": self._shm_path, "size": len(region)}, "shm_buffers": layout}, {}

    def _shared(self, size):
        """A shared-memory file of at least ``size`` bytes, mapped here (made once per size)."""
        if self._shm is not None and len(self._shm) >= size:
            return self._shm
        self.drop_shared()
        folder = "/dev/shm" if os.path.isdir("/dev/shm") else None
        fd, path = tempfile.mkstemp(prefix="himemvln-habitat-", suffix=".buf", dir=folder)
        try:
            os.ftruncate(fd, size)
            self._shm = mmap.mmap(fd, size)
        finally:
            os.close(fd)
        self._shm_path = path
        return self._shm

    def drop_shared(self):
        """Forget the shared-memory file (a new client maps a new one: the last has unlinked
        its file)."""
        if self._shm is not None:
            self._shm.close()
            self._shm = None
        if self._shm_path is not None and os.path.exists(self._shm_path):
            os.unlink(self._shm_path)  # the client unlinks it once mapped; else here
        self._shm_path = None

    def op_close(self):
        if self.sim is not None:
            self.sim.close()
        self.sim = None
        self.scene = None
        self.drop_shared()
        return {}


# -- the server -----------------------------------------------------------------------------


def parse_address(address):
    """``("unix", path)`` or ``("tcp", (host, port))``; TCP only on a loopback address."""
    if address.startswith("unix://"):
        return "unix", address[len("unix://") :]
    if address.startswith("tcp://"):
        host, _, port = address[len("tcp://") :].rpartition(":")
        host = host.strip("[]")
        if host not in ("127.0.0.1", "localhost", "::1"):
            raise ValueError(
                f"tcp address {address!r}: the sidecar listens on loopback only "
                "(127.0.0.1, ::1, localhost)"
            )
        try:
            return "tcp", (host, int(port))
        except ValueError:
            raise ValueError(f"tcp address {address!r} has no port number") from None
    raise ValueError(f"address {address!r} must be unix:///path or tcp://127.0.0.1:PORT")


def _listen(address):
    kind, where = parse_address(address)
    if kind == "unix":
        if os.path.exists(where):
            os.unlink(where)
        server = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        old = os.umask(0o177)  # only this user may connect
        try:
            server.bind(where)
        finally:
            os.umask(old)
        server.listen(1)
        return server, address
    family = socket.AF_INET6 if ":" in where[0] else socket.AF_INET
    server = socket.socket(family, socket.SOCK_STREAM)
    server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    server.bind(where)
    server.listen(1)
    host, port = server.getsockname()[:2]
    shown = host if family == socket.AF_INET else f"[{host}]"
    return server, f"tcp://{shown}:{port}"


def serve_connection(conn, session, token):
    """Answer requests until the client closes; the first must be hello with the token."""
    session.drop_shared()
    if conn.family != socket.AF_UNIX:
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    greeted = False
    while True:
        try:
            header, _ = recv_message(conn)
        except EOFError:
            return
        received = time.monotonic()  # system-wide clock: the client can tell waits apart
        op, args = header.get("op"), header.get("args") or {}
        if not greeted:
            if op != "hello":
                send_message(conn, _error("PermissionError", "the first request must be hello"))
                return
            if token is not None and not hmac.compare_digest(
                str(args.get("token") or "").encode("utf-8"), token.encode("utf-8")
            ):
                send_message(conn, _error("PermissionError", "wrong or missing token"))
                return
            greeted = True
        t0 = time.perf_counter()
        try:
            result, buffers = session.dispatch(op, args)
        except Exception as exc:  # noqa: BLE001 - every failure goes back to the client
            send_message(conn, _error(type(exc).__name__, str(exc)))
            continue
        compute_ms = (time.perf_counter() - t0) * 1000.0  # lets a client tell transport apart
        reply = {"ok": True, "result": result, "compute_ms": compute_ms, "received": received}
        try:
            json.dumps(result, allow_nan=False)
        except ValueError as exc:  # NaN from the simulator: strict JSON has no such number
            send_message(conn, _error("ValueError", f"{op} gave no JSON result: {exc}"))
            continue
        reply["sent"] = time.monotonic()
        send_message(conn, reply, buffers)


def _error(kind, message):
    return {"ok": False, "error": {"type": kind, "message": message}}


def _watch_stdin():
    """Exit when stdin closes: the process that started this sidecar has gone."""
    fd = sys.stdin.fileno()  # the raw fd: a daemon thread in sys.stdin would abort shutdown
    try:
        while os.read(fd, 65536):
            pass
    finally:
        os._exit(0)


def main(argv=None):
    parser = argparse.ArgumentParser(
        description="Serve habitat-sim to himemvln over a local socket (see the module doc)."
    )
    parser.add_argument(
        "--listen", required=True, help="unix:///path/to.sock or tcp://127.0.0.1:PORT (port 0: any)"
    )
    parser.add_argument(
        "--token-file",
        help=f"file holding the token clients must send (default: ${TOKEN_ENV}; required for tcp)",
    )
    parser.add_argument(
        "--once", action="store_true", help="exit when the first client disconnects"
    )
    parser.add_argument(
        "--watch-stdin",
        action="store_true",
        help="exit when stdin closes (the parent process is gone)",
    )
    args = parser.parse_args(argv)
    token = os.environ.get(TOKEN_ENV)
    if args.token_file:
        with open(args.token_file, encoding="utf-8") as fh:
            token = fh.read().strip()
    try:
        kind, _ = parse_address(args.listen)
    except ValueError as exc:
        parser.error(str(exc))
    if kind == "tcp" and not token:
        parser.error(f"a tcp sidecar needs a token: set ${TOKEN_ENV} or pass --token-file")
    try:
        session = HabitatSession()
    except ImportError as exc:
        sys.stderr.write(f"habitat sidecar: cannot import habitat_sim in {sys.executable}: {exc}\n")
        return 3
    if args.watch_stdin:
        threading.Thread(target=_watch_stdin, daemon=True).start()
    server, bound = _listen(args.listen)
    sys.stdout.write(f"READY {bound}\n")
    sys.stdout.flush()
    try:
        while True:
            conn, _ = server.accept()
            try:
                serve_connection(conn, session, token)
            except (OSError, ProtocolError) as exc:
                sys.stderr.write(f"habitat sidecar: connection dropped: {exc}\n")
            finally:
                conn.close()
            if args.once:
                break
    finally:
        session.op_close()
        server.close()
        if kind == "unix" and os.path.exists(args.listen[len("unix://") :]):
            os.unlink(args.listen[len("unix://") :])
    return 0


if __name__ == "__main__":
    sys.exit(main())
