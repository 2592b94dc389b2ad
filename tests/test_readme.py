"""The README's quick start is what CI runs: keep the two in step."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _bash_blocks(text: str) -> list[str]:
    return re.findall(r"```bash\n(.*?)```", text, flags=re.S)


def test_ci_runs_the_readme_test_command() -> None:
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    quick = readme.split("## Quick start", 1)[1].split("\n## ", 1)[0]
    blocks = [b.strip() for b in _bash_blocks(quick)]
    assert len(blocks) == 2, "the quick start is exactly two commands"
    main_job, tests = blocks
    assert "himemvln eval" in main_job and "pip install" in main_job
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8")
    match = re.search(r'TEST_COMMAND="(.*)"', ci)
    assert match, ".ci/run names its test command"
    assert match.group(1) == tests
    assert 'bash -c "$TEST_COMMAND"' in ci


def test_readme_commands_exist() -> None:
    from himemvln.cli.main import COMMAND_MODULES

    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    names = {m.rsplit(".", 1)[1].replace("_", "-") for m in COMMAND_MODULES}
    names.add("calibrate-localer")
    for command in set(re.findall(r"himemvln ([a-z][a-z-]+)", readme)):
        assert command in names, f"README mentions 'himemvln {command}', which does not exist"
