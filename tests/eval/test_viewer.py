"""The episode viewer, per-step images and videos, on a house run and an LLM run: real eval
runs, the real renderer, a real headless Chromium and the real encoder."""

from __future__ import annotations

import io
import json
import os
import re
import shutil
import subprocess
import sys
import urllib.request
from pathlib import Path
from typing import Any

import pytest
from eval_helpers import eval_argv
from headless_chromium import HeadlessChromium, chromium_path
from PIL import Image

from himemvln.cli.main import main
from scripted_server import ScriptedServer, json_answer

VIEWS = 12


def _lines(run: Path) -> list[dict[str, Any]]:
    return [json.loads(x) for x in (run / "episodes.jsonl").open(encoding="utf-8")]


def _js_data(path: Path) -> Any:
    text = path.read_text(encoding="utf-8")
    m = re.fullmatch(r"HIMEM\.(index|episode)\((.*)\);\n", text, re.S)
    assert m, f"{path} is not a HIMEM data script"
    return json.loads(m.group(2).replace("<\\/", "</"))


@pytest.fixture(scope="module")
def house_run(mini_split: dict[str, Path], tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("viewer") / "house"
    assert main(eval_argv(mini_split, out, "--limit", "2", "--no-plots")) == 0
    return out


@pytest.fixture(scope="module")
def llm_run(mini_split: dict[str, Path], tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("viewer") / "llm"
    with ScriptedServer() as server:  # every answer: candidate 0, well-formed JSON
        argv = eval_argv(
            mini_split,
            out,
            "--limit",
            "2",
            "--no-plots",
            "--navigator",
            "llm",
            "--llm-url",
            server.url,
            "--model",
            "scripted-model",
        )
        assert main(argv) == 0
    return out


# -- per-step images ------------------------------------------------------------------------------
def test_each_step_names_a_bounded_view_strip(house_run: Path) -> None:
    for line in _lines(house_run):
        steps = line["log"]["steps"]
        assert steps
        for k, step in enumerate(steps):
            name = step["view_strip"]
            assert name == f"frames/{line['episode_id']}/step_{k:03d}.jpg"
            with Image.open(house_run / name) as image:
                assert image.size == (VIEWS * 64, 64)  # run.step_images' default, 64 px a view


def test_episodes_score_the_same_with_images_off(
    mini_split: dict[str, Path], house_run: Path, tmp_path: Path
) -> None:
    off = tmp_path / "off"
    argv = eval_argv(mini_split, off, "--limit", "2", "--no-plots", "--set", "run.step_images=0")
    assert main(argv) == 0
    assert not (off / "frames").exists()
    for on_line, off_line in zip(_lines(house_run), _lines(off), strict=True):
        assert on_line["positions"] == off_line["positions"]
        assert on_line["metrics"] == off_line["metrics"]
        assert [s["action"] for s in on_line["log"]["steps"]] == [
            s["action"] for s in off_line["log"]["steps"]
        ]
        assert all("view_strip" not in s for s in off_line["log"]["steps"])
    # same behaviour: the images are no part of the fingerprint, and the folder resumes
    on = json.loads((house_run / "summary.json").read_text())
    off_summary = json.loads((off / "summary.json").read_text())
    assert on["config_fingerprint"] == off_summary["config_fingerprint"]
    assert main(argv[:-2] + ["--set", "run.step_images=32"]) == 0  # resumes: nothing to run
    # a run without images (switched off, or from before they were recorded) still views
    assert main(["view", str(off)]) == 0
    entry = _js_data(off / "viewer" / "data" / "index.js")["episodes"][0]
    steps = _js_data(off / "viewer" / "data" / f"{entry['slug']}.js")["steps"]
    assert steps and all(step["view_strip"] is None for step in steps)


# -- the site -------------------------------------------------------------------------------------
def test_view_writes_a_self_contained_site(house_run: Path, tmp_path: Path) -> None:
    site = tmp_path / "site"
    assert main(["view", str(house_run), "--out", str(site)]) == 0
    index = _js_data(site / "data" / "index.js")
    lines = {str(line["episode_id"]): line for line in _lines(house_run)}
    assert [e["id"] for e in index["episodes"]] == list(lines)
    for entry in index["episodes"]:
        line = lines[entry["id"]]
        expected = "STOP" if line["stopped"] else "step limit"
        assert entry["ended"].startswith(expected)
        assert entry["metrics"]["SR"] == line["metrics"]["vlnce"]["SR"]
        data = _js_data(site / "data" / f"{entry['slug']}.js")
        assert len(data["steps"]) == line["steps"]
        assert (site / data["map"]["image"]).is_file()
        for step in data["steps"]:
            assert (site / step["view_strip"]).is_file()  # copied: the site stands alone
            assert step["candidates"] and step["localer_text"] and step["globaler_text"]
        assert data["graph"]["nodes"] and data["localizations"]
    for name in ("index.html", "viewer.js", "viewer.css"):
        assert (site / name).is_file()


def test_an_errored_episode_is_listed_with_its_error(
    house_run: Path, mini_split: dict[str, Path], tmp_path: Path
) -> None:
    from himemvln.datasets.r2r import load_episodes

    run = tmp_path / "run"
    shutil.copytree(house_run, run, ignore=shutil.ignore_patterns("viewer", "videos"))
    third = load_episodes(mini_split["episodes"])[2]
    error = {
        "type": "EnvError",
        "message": "the simulator crashed",
        "fatal": False,
        "traceback_digest": "abc",
        "traceback": "Traceback: the simulator crashed",
    }
    line = {
        "episode_id": third.episode_id,
        "status": "error",
        "error": error,
        "walked": None,
        "seed": 1,
        "wall_s": 0.1,
        "log": {},
    }
    with (run / "episodes.jsonl").open("a") as handle:
        handle.write(json.dumps(line) + "\n")
    site = tmp_path / "site"
    assert main(["view", str(run), "--out", str(site)]) == 0
    entries = {e["id"]: e for e in _js_data(site / "data" / "index.js")["episodes"]}
    assert entries[third.episode_id]["ended"] == "error"
    assert entries[third.episode_id]["error"] == "the simulator crashed"
    data = _js_data(site / "data" / f"{entries[third.episode_id]['slug']}.js")
    assert data["steps"] == [] and data["traceback"].startswith("Traceback")


def test_view_serve_serves_the_site_on_loopback(house_run: Path, tmp_path: Path) -> None:
    site = tmp_path / "site"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "himemvln.cli.main",
            "view",
            str(house_run),
            "--out",
            str(site),
            "--serve",
            "--port",
            "0",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert proc.stdout is not None
        url = None
        for text in proc.stdout:
            m = re.search(r"at (http://127\.0\.0\.1:\d+/)", text)
            if m:
                url = m.group(1)
                break
        assert url, proc.stderr.read() if proc.stderr else "no serving line"
        with urllib.request.urlopen(url + "index.html", timeout=30) as reply:
            assert b'<script src="data/index.js">' in reply.read()
        with urllib.request.urlopen(url + "data/index.js", timeout=30) as reply:
            assert reply.read().startswith(b"HIMEM.index(")
    finally:
        proc.terminate()
        proc.wait(timeout=30)


def test_view_of_a_folder_without_episodes_names_the_file(tmp_path: Path, capsys) -> None:
    (tmp_path / "config.yaml").write_text("run: {split: house-val}\n")
    assert main(["view", str(tmp_path)]) == 2
    assert "episodes.jsonl: no episode has ended yet" in capsys.readouterr().err


def _browser_or_skip() -> Path:
    binary = chromium_path()
    if binary is None:
        if os.environ.get("CI"):
            pytest.fail("/usr/bin/chromium is missing in CI (.ci/run installs it)")
        pytest.skip(
            "headless Chromium (/usr/bin/chromium) is not installed: apt-get install "
            "chromium (.ci/run does)"
        )
    pytest.importorskip("websocket", reason="websocket-client (the dev extra) drives Chromium")
    return binary


def _not_blank(png: bytes) -> None:
    image = Image.open(io.BytesIO(png)).convert("RGB")
    colours = image.getcolors(maxcolors=1 << 20) or []
    assert image.size[0] > 400 and len(colours) > 50, "the screenshot is (nearly) one colour"


def test_site_in_headless_chromium(house_run: Path, tmp_path: Path) -> None:
    binary = _browser_or_skip()
    site = tmp_path / "site"
    assert main(["view", str(house_run), "--out", str(site)]) == 0
    url = (site / "index.html").as_uri()
    first = _js_data(site / "data" / "index.js")["episodes"][0]
    with HeadlessChromium(binary) as browser:
        browser.open(url)
        assert browser.wait_for("document.querySelectorAll('#episode-list tbody tr').length") == 2
        browser.evaluate(
            "(() => { const f = document.getElementById('filter'); "
            f"f.value = {json.dumps(first['instruction'][:30])}; "
            "f.dispatchEvent(new Event('input')); })()"
        )
        assert browser.evaluate("document.querySelectorAll('#episode-list tbody tr').length") == 1
        browser.open(f"{url}#episode={first['id']}")
        title = browser.wait_for("document.getElementById('step-title')?.textContent")
        assert title.startswith("Step 0:")
        assert browser.wait_for(
            "document.querySelector('#map img').complete && "
            "document.querySelector('#map img').naturalWidth"
        )
        shown = browser.evaluate(
            "(() => { const s = document.getElementById('step-slider'); s.value = 2; "
            "s.dispatchEvent(new Event('input')); return [document.getElementById('step-panel')"
            ".dataset.step, document.getElementById('step-title').textContent, "
            "document.querySelectorAll('#view-strip .tile').length, "
            "document.querySelectorAll('#candidates tr').length]; })()"
        )
        assert shown[0] == "2" and shown[1].startswith("Step 2:")
        assert shown[2] == VIEWS and shown[3] > 1
        _not_blank(browser.screenshot())
        assert browser.console_errors == []


def test_llm_run_shows_prompt_answer_and_parse_status(llm_run: Path, tmp_path: Path) -> None:
    site = tmp_path / "site"
    assert main(["view", str(llm_run), "--out", str(site)]) == 0
    entry = _js_data(site / "data" / "index.js")["episodes"][0]
    data = _js_data(site / "data" / f"{entry['slug']}.js")
    step = data["steps"][0]
    assert step["messages"] and step["raw_output"] == json_answer(0)
    assert step["parse_status"] == "ok" and step["choice"] == 0
    if chromium_path() is None:
        return  # the page itself is checked by test_site_in_headless_chromium's skip reason
    with HeadlessChromium(_browser_or_skip()) as browser:
        browser.open(f"{(site / 'index.html').as_uri()}#episode={entry['id']}")
        assert browser.wait_for(
            "document.getElementById('raw-answer')?.textContent"
        ) == json_answer(0)
        assert (
            "instruction"
            in browser.evaluate("document.getElementById('prompt').textContent").lower()
        )
        assert browser.evaluate("document.getElementById('parse-status').textContent") == "ok"
        assert browser.console_errors == []


# -- report.md and compare ------------------------------------------------------------------------
def test_report_heads_protocols_shows_sdtw_and_how_each_episode_ended(house_run: Path) -> None:
    report = (house_run / "report.md").read_text()
    assert "| protocol | TL (m) |" in report and "| SDTW (%) |" in report
    assert "| vlnce |" in report and "| run |" not in report.split("## Navigation amnesia")[0]
    rows = {
        line.split("|")[1].strip(): line
        for line in report.splitlines()
        if line.startswith("| ") and line.count("|") == 10
    }
    for line in _lines(house_run):
        row = rows[str(line["episode_id"])]
        ended = row.rstrip(" |").rsplit("|", 1)[1].strip()
        assert ended == (
            "STOP at step limit"
            if line["steps"] >= 8
            else "STOP"
            if line["stopped"]
            else "step limit"
        )
        assert f"| {100 * line['metrics']['vlnce']['SDTW']:.2f} |" in row


def test_compare_fits_80_columns(
    house_run: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setenv("COLUMNS", "80")
    capsys.readouterr()
    assert main(["compare", str(house_run), str(house_run)]) == 0  # with the paired table
    out = capsys.readouterr().out
    assert "paired differences" in out
    assert "…" not in out
    assert max(len(line) for line in out.splitlines()) <= 80
    metrics = json.loads((house_run / "summary.json").read_text())["metrics"]["vlnce"]
    for key in ("TL", "NE"):
        assert f"{metrics[key]:.2f}" in out
    for key in ("nDTW", "SR", "SPL", "revisit_rate", "reversal_rate"):
        assert f"{100 * metrics[key]:.2f}" in out


# -- videos ---------------------------------------------------------------------------------------
def test_view_video_has_a_frame_per_decision_step(house_run: Path, tmp_path: Path) -> None:
    imageio_ffmpeg = pytest.importorskip("imageio_ffmpeg", reason="the 'video' extra")
    from himemvln.eval.video import FRAME_SIZE

    site = tmp_path / "site"
    assert main(["view", str(house_run), "--out", str(site), "--video"]) == 0
    entry = _js_data(site / "data" / "index.js")["episodes"][0]
    data = _js_data(site / "data" / f"{entry['slug']}.js")
    reader = imageio_ffmpeg.read_frames(str(site / data["video"]))
    meta = next(reader)
    frames = sum(1 for _ in reader)
    assert tuple(meta["size"]) == FRAME_SIZE
    assert frames == len(data["steps"])


def test_eval_video_on_a_finished_run_adds_the_videos(
    mini_split: dict[str, Path], house_run: Path
) -> None:
    pytest.importorskip("imageio_ffmpeg", reason="the 'video' extra")
    assert main(eval_argv(mini_split, house_run, "--limit", "2", "--no-plots", "--video")) == 0
    for line in _lines(house_run):
        assert (house_run / "videos" / f"{line['episode_id']}.mp4").stat().st_size > 1000


def test_eval_video_without_step_images_is_refused_before_running(
    mini_split: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    pytest.importorskip("imageio_ffmpeg", reason="the 'video' extra")
    out = tmp_path / "run"
    argv = eval_argv(mini_split, out, "--limit", "1", "--video", "--set", "run.step_images=0")
    assert main(argv) == 2
    assert "--video needs the per-step images: run.step_images is 0" in capsys.readouterr().err
    assert not (out / "episodes.jsonl").exists()
