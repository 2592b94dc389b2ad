"""``himemvln habitat-sidecar``: the file to copy, and that the copy runs on its own."""

from __future__ import annotations

import subprocess

from habitat_double import PYTHON, make_episode, sidecar_env

from himemvln.cli.main import main
from himemvln.envs.checker import check_env
from himemvln.envs.habitat import SIDECAR_PATH, HabitatEnv, SidecarClient
from himemvln.envs.habitat.sensors import RigConfig


def test_print_path_names_the_sidecar_file(capsys):
    assert main(["habitat-sidecar", "--print-path"]) == 0
    assert capsys.readouterr().out.strip() == str(SIDECAR_PATH)
    assert SIDECAR_PATH.name == "sidecar.py" and SIDECAR_PATH.is_file()


def test_a_copy_outside_the_package_serves_on_its_own(tmp_path, scenes_dir, capsys):
    folder = tmp_path / "vlnce"
    folder.mkdir()
    assert main(["habitat-sidecar", "--copy-to", str(folder)]) == 0
    copy = folder / "sidecar.py"
    assert capsys.readouterr().out.strip() == str(copy)
    assert copy.read_bytes() == SIDECAR_PATH.read_bytes()
    sock = tmp_path / "h.sock"
    env = sidecar_env("0.1.7")
    proc = subprocess.Popen(
        [
            PYTHON,
            "-I",
            "-c",
            "import sys; sys.modules['himemvln'] = None; "  # unimportable
            "sys.path.insert(0, sys.argv[1]); import runpy; "
            "sys.argv = sys.argv[2:]; runpy.run_path(sys.argv[0], run_name='__main__')",
            env["PYTHONPATH"],
            str(copy),
            "--listen",
            f"unix://{sock}",
            "--once",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        env=env,
        cwd=folder,
    )
    try:
        assert proc.stdout is not None
        assert proc.stdout.readline().decode().startswith("READY unix://")
        client = SidecarClient(f"unix://{sock}")
        assert client.info["habitat_sim"] == "0.1.7"
        habitat = HabitatEnv(scenes_dir, backend=client, rig=RigConfig(rgb_size=8, depth_size=6))
        check_env(habitat, make_episode())
        habitat.close()
        assert proc.wait(timeout=10) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
