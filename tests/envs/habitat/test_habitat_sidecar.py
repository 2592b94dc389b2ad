"""The sidecar as a real subprocess over a Unix socket and loopback TCP, against the double.

The subprocess imports the strict double as ``habitat_sim`` (its folder on PYTHONPATH); the
same episode and seed must give the same observations and trajectory as in-process.
"""

from __future__ import annotations

import ast
import json
import math
import os
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from habitat_double import PYTHON, X1, Z0, habitat_sim_double, make_episode, sidecar_env

from himemvln.agent import AgentConfig, HiMemVLNAgent
from himemvln.core import MoveTo, Stop, Waypoint
from himemvln.envs.checker import check_env
from himemvln.envs.habitat import (
    SIDECAR_PATH,
    HabitatEnv,
    LocalBackend,
    SidecarClient,
    spawn_sidecar,
)
from himemvln.envs.habitat import sidecar as wire
from himemvln.errors import EnvError
from himemvln.eval.episode_loop import run_episode
from himemvln.navigator import make_navigator

MOVES = [MoveTo(0.3, 1.0), MoveTo(2.0, 0.75), MoveTo(5.5, 2.5), MoveTo(0.0, 3.0), Stop()]


def _walk(env: HabitatEnv, episode, seed: int):
    seen = [env.reset(episode, seed=seed)]
    seen += [env.step(a).observation for a in MOVES]
    return seen, env.trajectory()


@pytest.mark.parametrize("version", ["0.1.7", "0.3.4"])
def test_sidecar_and_in_process_give_identical_trajectories(small_rig, scenes_dir, version):
    episode = make_episode(start=(0.5, 0.0, -0.5), heading=0.7, goal=(3.0, 0.0, 1.0))
    local = HabitatEnv(scenes_dir, backend=LocalBackend(habitat_sim_double(version)), rig=small_rig)
    remote = HabitatEnv(
        scenes_dir, backend=spawn_sidecar(PYTHON, env=sidecar_env(version)), rig=small_rig
    )
    assert remote.backend.info["habitat_sim"] == version
    check_env(remote, episode)
    seen_a, traj_a = _walk(local, episode, seed=5)
    seen_b, traj_b = _walk(remote, episode, seed=5)
    assert traj_a.to_json() == traj_b.to_json()
    assert traj_a.collisions > 0  # the walk reaches a wall: sliding is compared too
    for a, b in zip(seen_a, seen_b, strict=True):
        assert a.pose == b.pose
        for kind in ("rgb", "depth", "semantic"):
            assert getattr(a.panorama, kind).tobytes() == getattr(b.panorama, kind).tobytes()
        assert a.panorama.labels == b.panorama.labels
    process = remote.backend._process
    remote.close()
    local.close()
    assert process.wait(timeout=10) == 0  # the sidecar stops with its client


class _FixedCandidates:
    """A waypoint predictor double: the same two candidates everywhere, straight ahead 3 m and
    back 1 m (from the start below, ahead lands beyond the -z wall)."""

    max_candidates = 2

    def predict(self, panorama, came_from=None):
        return [Waypoint(0.0, 3.0), Waypoint(math.pi, 1.0)]


def _landing(pose, c):
    x, y, z = pose.position
    a = pose.heading + c.angle
    return (x - math.sin(a) * c.distance, y, z - math.cos(a) * c.distance)


@pytest.mark.parametrize("version", ["0.1.7", "0.3.4"])
def test_is_navigable_over_the_sidecar_keeps_the_agents_candidates_on_the_navmesh(
    small_rig, scenes_dir, version
):
    probes = [
        (1.0, 0.0, 1.0),
        (X1 + 0.05, 0.0, 0.0),
        (6.0, 0.0, 0.0),
        (9.0, 0.0, 0.0),
        (1.0, 0.6, 1.0),
        (1.0, 1.0),
    ]
    episode = make_episode(start=(0.0, 0.0, Z0 + 1.0), heading=0.0)  # facing -z, 1 m to the wall
    local = HabitatEnv(scenes_dir, backend=LocalBackend(habitat_sim_double(version)), rig=small_rig)
    remote = HabitatEnv(
        scenes_dir,
        backend=spawn_sidecar(PYTHON, env=sidecar_env(version)),
        rig=small_rig,
        max_decision_steps=3,
    )
    answers = []
    for env in (local, remote):
        env.reset(episode, seed=0)
        answers.append([env.is_navigable(p) for p in probes])
    assert answers[0] == answers[1] == [True, False, False, True, False, True]
    local.close()
    steps = {}
    for on in (False, True):  # the runner hands the sidecar env's floor test to the agent
        agent = HiMemVLNAgent(
            _FixedCandidates(),
            None,
            None,
            None,
            None,
            make_navigator("heuristic"),
            AgentConfig(navigable_candidates=on),
        )
        outcome = run_episode(remote, agent, episode, seed=0)
        assert outcome.error is None and outcome.log is not None
        steps[on] = outcome.log.steps
    first = {on: [(c.angle, c.distance) for c in s[0].candidates] for on, s in steps.items()}
    back = round(math.pi, 4)  # the step records keep 4 decimals
    assert first == {False: [(0.0, 3.0), (back, 1.0)], True: [(back, 1.0)]}
    remote.reset(episode, seed=0)
    assert all(
        remote.is_navigable(_landing(step.pose, c)) for step in steps[True] for c in step.candidates
    )
    remote.close()


def test_errors_in_the_sidecar_come_back_as_env_errors(small_rig, scenes_dir):
    env = HabitatEnv(
        scenes_dir,
        backend=spawn_sidecar(PYTHON, env=sidecar_env("0.1.7")),
        rig=small_rig,
        scene_dataset_config="/data/mp3d.scene_dataset_config.json",
    )
    with pytest.raises(EnvError, match="open_scene failed: ValueError: .*0.1.7 has no scene"):
        env.reset(make_episode())
    with pytest.raises(EnvError, match="unknown operation 'teleport'"):
        env.backend.call("teleport")
    with pytest.raises(EnvError, match="place: the arguments are not strict JSON"):
        env.backend.call("place", position=[math.nan, 0.0, 0.0], rotation=[0.0, 0.0, 0.0, 1.0])
    env.close()


def test_a_sidecar_exits_when_its_parent_goes_and_a_dead_one_is_an_env_error():
    client = spawn_sidecar(PYTHON, env=sidecar_env("0.3.4"))
    process = client._process
    process.stdin.close()  # what the parent's death does to the pipe
    assert process.wait(timeout=10) == 0
    with pytest.raises(EnvError, match="habitat sidecar unix://.*: state: the connection failed"):
        client.call("state")
    client.close()


def test_a_python_without_habitat_sim_is_named_in_the_error():
    env = dict(os.environ)
    env.pop("PYTHONPATH", None)
    with pytest.raises(EnvError, match="(?s)did not start.*cannot import habitat_sim"):
        spawn_sidecar(PYTHON, env=env)
    with pytest.raises(EnvError, match="env.habitat_python=/no/such/python: not an executable"):
        spawn_sidecar("/no/such/python")


def _start_tcp(token: str) -> tuple[subprocess.Popen, str]:
    env = sidecar_env("0.3.4")
    env[wire.TOKEN_ENV] = token
    proc = subprocess.Popen(
        [PYTHON, str(SIDECAR_PATH), "--listen", "tcp://127.0.0.1:0"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        env=env,
    )
    assert proc.stdout is not None
    line = proc.stdout.readline().decode().strip()
    assert line.startswith("READY tcp://127.0.0.1:"), line
    return proc, line.split()[1]


def test_loopback_tcp_needs_the_token(small_rig, scenes_dir):
    proc, address = _start_tcp("s3cret")
    try:
        with pytest.raises(EnvError, match="hello failed: PermissionError: wrong or missing"):
            SidecarClient(address, token="guess")
        with pytest.raises(EnvError, match="hello failed: PermissionError"):
            SidecarClient(address)
        client = SidecarClient(address, token="s3cret")
        env = HabitatEnv(scenes_dir, backend=client, rig=small_rig)
        check_env(env, make_episode())
        env.close()
    finally:
        proc.terminate()
        proc.wait(timeout=10)


def test_tcp_refuses_other_hosts_and_needs_a_token():
    for argv, message in (
        (["--listen", "tcp://0.0.0.0:7788"], b"loopback only"),
        (["--listen", "tcp://127.0.0.1:0"], b"needs a token"),
        (["--listen", "http://x"], b"must be unix:///path or tcp://"),
    ):
        env = sidecar_env("0.3.4")
        env.pop(wire.TOKEN_ENV, None)
        done = subprocess.run([PYTHON, str(SIDECAR_PATH), *argv], capture_output=True, env=env)
        assert done.returncode == 2 and message in done.stderr, done.stderr


def test_the_wire_format_is_json_headers_and_raw_buffers_never_pickle():
    a, b = socket.socketpair()
    arrays = {
        "rgb": np.arange(2 * 3 * 4 * 3, dtype=np.uint8).reshape(2, 3, 4, 3),
        "depth": np.linspace(0, 9.5, 24, dtype=np.float32).reshape(2, 3, 4),
        "ids": np.array([[0, 2**32 - 1]], np.uint32),
        "big_endian": np.array([1.5, -2.0], dtype=">f8"),
    }
    wire.send_message(a, {"op": "render", "args": {"x": [1.0, None]}}, arrays)
    header, got = wire.recv_message(b)
    assert header == {"op": "render", "args": {"x": [1.0, None]}}
    for name, arr in arrays.items():
        assert got[name].shape == arr.shape and np.array_equal(got[name], arr)
    # the bytes on the wire: length, JSON, then the buffers as they are in memory
    wire.send_message(a, {"ok": True}, {"v": np.array([1, 2], np.int32)})
    raw = b.recv(4096)
    (n,) = wire._LENGTH.unpack(raw[:4])
    assert json.loads(raw[4 : 4 + n])["buffers"] == [{"name": "v", "dtype": "int32", "shape": [2]}]
    assert raw[4 + n :] == np.array([1, 2], "<i4").tobytes()
    imported = {
        alias.name.split(".")[0]
        for node in ast.walk(ast.parse(SIDECAR_PATH.read_text()))
        if isinstance(node, ast.Import | ast.ImportFrom)
        for alias in (node.names if isinstance(node, ast.Import) else [ast.alias(node.module)])
    }
    assert imported == {
        "argparse",
        "hmac",
        "json",
        "math",
        "mmap",
        "os",
        "socket",
        "struct",
        "sys",
        "tempfile",
        "threading",
        "time",
        "numpy",
        "habitat_sim",
    }
    with pytest.raises(wire.ProtocolError):
        wire.send_message(a, {}, {"o": np.array([object()])})
    a.sendall(wire._LENGTH.pack(5) + b"[1,2]")
    with pytest.raises(wire.ProtocolError, match="JSON object"):
        wire.recv_message(b)
    a.close()
    with pytest.raises(EOFError):
        wire.recv_message(b)
    b.close()


def test_inf_travels_as_null(small_rig, scenes_dir):
    client = spawn_sidecar(PYTHON, env=sidecar_env("0.2.5"))
    env = HabitatEnv(scenes_dir, backend=client, rig=small_rig)
    env.reset(make_episode(goal=(9.0, 0.0, 0.0)))
    assert env.trajectory().geodesic_distances == (math.inf,)
    env.close()


def _vermin(*args: str) -> subprocess.CompletedProcess[str]:
    vermin = "import sys, vermin; sys.exit(vermin.main())"
    done = subprocess.run([sys.executable, "-c", vermin, *args], capture_output=True, text=True)
    if "No module named 'vermin'" in done.stderr:
        pytest.fail("vermin is missing: pip install -e '.[dev]'")
    return done


def test_vermin_proves_the_sidecar_runs_on_python_3_6():
    done = _vermin("-t=3.6-", "--no-tips", "--violations", "--eval-annotations", str(SIDECAR_PATH))
    assert done.returncode == 0, done.stdout + done.stderr
    report = _vermin("--no-tips", "--eval-annotations", str(SIDECAR_PATH)).stdout
    minimum = report.split("Minimum required versions:")[1].split()[0]
    assert (3, 0) < tuple(int(v) for v in minimum.split(".")) <= (3, 6), report


def test_panoramas_by_shared_memory_and_by_socket_are_the_same_bytes(small_rig, scenes_dir):
    shm_dir = Path("/dev/shm")
    before = set(shm_dir.glob("himemvln-habitat-*")) if shm_dir.is_dir() else set()
    by_shm = spawn_sidecar(PYTHON, env=sidecar_env("0.3.4"))
    proc = by_shm._process
    env_a = HabitatEnv(scenes_dir, backend=by_shm, rig=small_rig)
    seen_a, traj_a = _walk(env_a, make_episode(heading=1.0), seed=1)
    assert by_shm._shm is not None  # the panoramas did come through shared memory
    env_a.close()
    assert proc.wait(timeout=10) == 0
    plain = spawn_sidecar(PYTHON, env=sidecar_env("0.3.4"))
    plain._use_shm = False
    env_b = HabitatEnv(scenes_dir, backend=plain, rig=small_rig)
    seen_b, traj_b = _walk(env_b, make_episode(heading=1.0), seed=1)
    assert plain._shm is None
    env_b.close()
    assert traj_a.to_json() == traj_b.to_json()
    for a, b in zip(seen_a, seen_b, strict=True):
        for kind in ("rgb", "depth", "semantic"):
            assert getattr(a.panorama, kind).tobytes() == getattr(b.panorama, kind).tobytes()
    after = set(shm_dir.glob("himemvln-habitat-*")) if shm_dir.is_dir() else set()
    assert after <= before  # the client unlinked the file once mapped


OTHER_PYTHONS = [p for p in os.environ.get("HIMEMVLN_SIDECAR_PYTHONS", "").split(os.pathsep) if p]


@pytest.mark.skipif(
    not OTHER_PYTHONS,
    reason="set HIMEMVLN_SIDECAR_PYTHONS to other interpreters with numpy (e.g. a Python 3.6 "
    "venv with numpy 1.19) to run the sidecar in them",
)
@pytest.mark.parametrize("python", OTHER_PYTHONS)
def test_the_sidecar_in_another_python_gives_the_same_walk(small_rig, scenes_dir, python):
    client = spawn_sidecar(python, env=sidecar_env("0.1.7"))
    remote = HabitatEnv(scenes_dir, backend=client, rig=small_rig)
    local = HabitatEnv(scenes_dir, backend=LocalBackend(habitat_sim_double("0.1.7")), rig=small_rig)
    check_env(remote, make_episode())
    episode = make_episode(start=(0.5, 0.0, -0.5), heading=0.7, goal=(3.0, 0.0, 1.0))
    seen_a, traj_a = _walk(local, episode, seed=5)
    seen_b, traj_b = _walk(remote, episode, seed=5)
    assert traj_a.to_json() == traj_b.to_json()
    for a, b in zip(seen_a, seen_b, strict=True):
        for kind in ("rgb", "depth", "semantic"):
            assert getattr(a.panorama, kind).tobytes() == getattr(b.panorama, kind).tobytes()
    remote.close()


def test_a_running_sidecar_serves_one_client_after_another(small_rig, scenes_dir, tmp_path):
    sock = tmp_path / "h.sock"
    proc = subprocess.Popen(
        [PYTHON, str(SIDECAR_PATH), "--listen", f"unix://{sock}"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        env=sidecar_env("0.3.4"),
    )
    try:
        assert proc.stdout is not None and proc.stdout.readline().startswith(b"READY ")
        for _ in range(2):  # each client maps (and unlinks) its own shared-memory file
            env = HabitatEnv(scenes_dir, backend=SidecarClient(f"unix://{sock}"), rig=small_rig)
            env.reset(make_episode())
            assert env.step(MoveTo(0.0, 0.5)).forward_steps_taken == 2
            assert env.backend._shm is not None  # by shared memory, not the socket fallback
            env.close()
    finally:
        proc.terminate()
        proc.wait(timeout=10)
