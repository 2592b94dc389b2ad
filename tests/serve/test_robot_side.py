"""The robot-side modules import neither the server (FastAPI) nor torch."""

from __future__ import annotations

import subprocess
import sys


def test_robot_modules_stay_light() -> None:
    code = (
        "import sys; import himemvln.serve.client, himemvln.serve.assembler, "
        "himemvln.serve.ros2, himemvln.serve.codec; "
        "heavy = [m for m in ('torch', 'fastapi', 'uvicorn', 'starlette', 'himemvln.serve.app', "
        "'himemvln.serve.sessions', 'himemvln.agent') if m in sys.modules]; "
        "print(heavy); sys.exit(1 if heavy else 0)"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.returncode == 0, result.stdout + result.stderr
