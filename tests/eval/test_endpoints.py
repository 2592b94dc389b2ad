"""Pinning workers to LLM endpoints: round robin, least loaded when every server reports its
queue (vLLM's /metrics), and a dead endpoint found by a refused connection. Real HTTP servers
on loopback."""

from __future__ import annotations

import threading
from collections.abc import Iterator
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import pytest

from himemvln.errors import ConfigError
from himemvln.eval.config import load_config
from himemvln.eval.executors.endpoints import EndpointPool, server_load
from himemvln.eval.llm_start import endpoints


class _VLLMMetrics:
    """A server that answers /v1/models and vLLM's /metrics with a given queue."""

    def __init__(self, running: float, waiting: float) -> None:
        body = (
            "# HELP vllm:num_requests_running Number of requests running.\n"
            f'vllm:num_requests_running{{model_name="m"}} {running}\n'
            f'vllm:num_requests_waiting{{model_name="m"}} {waiting}\n'
        ).encode()

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args: object) -> None:
                pass

            def do_GET(self) -> None:  # noqa: N802 - http.server's naming
                payload = body if self.path == "/metrics" else b'{"data": []}'
                self.send_response(200)
                self.send_header("Content-Length", str(len(payload)))
                self.end_headers()
                self.wfile.write(payload)

        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        threading.Thread(target=self.httpd.serve_forever, daemon=True).start()
        self.url = f"http://127.0.0.1:{self.httpd.server_address[1]}/v1"

    def stop(self) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()


@pytest.fixture
def busy_and_idle() -> Iterator[tuple[_VLLMMetrics, _VLLMMetrics]]:
    busy, idle = _VLLMMetrics(running=6, waiting=3), _VLLMMetrics(running=1, waiting=0)
    try:
        yield busy, idle
    finally:
        busy.stop()
        idle.stop()


def _refused_url() -> str:
    server = _VLLMMetrics(0, 0)
    server.stop()  # its port now refuses connections
    return server.url


def test_workers_go_round_robin_when_no_server_reports_its_queue() -> None:
    urls = [_refused_url(), _refused_url()]  # no /metrics answer from either
    pool = EndpointPool(urls)
    assert [pool.assign() for _ in range(4)] == [urls[0], urls[1], urls[0], urls[1]]


def test_the_least_loaded_server_gets_the_next_worker(
    busy_and_idle: tuple[_VLLMMetrics, _VLLMMetrics],
) -> None:
    busy, idle = busy_and_idle
    assert server_load(busy.url) == 9.0 and server_load(idle.url) == 1.0
    pool = EndpointPool([busy.url, idle.url])
    assert pool.assign() == idle.url and pool.assign() == idle.url


def test_an_endpoint_that_refuses_connections_is_dead_and_gets_no_worker(
    busy_and_idle: tuple[_VLLMMetrics, _VLLMMetrics],
) -> None:
    busy, _ = busy_and_idle
    gone = _refused_url()
    pool = EndpointPool([gone, busy.url])
    assert not pool.check_dead(busy.url)  # it answers: an error there is the episode's
    assert pool.check_dead(gone) and pool.live() == [busy.url]
    assert {pool.assign() for _ in range(3)} == {busy.url}


def test_several_endpoints_are_a_list_and_the_local_executor_refuses_them() -> None:
    from himemvln.eval.pipeline import _check_endpoints

    config = load_config(
        None, ["navigator.kind=llm", "navigator.url=[http://a:8000/v1, http://b:8001/v1]"]
    )
    assert endpoints(config.navigator) == ["http://a:8000/v1", "http://b:8001/v1"]
    with pytest.raises(ConfigError, match="several endpoints need --executor ray"):
        _check_endpoints(config)
    ray = load_config(
        None,
        [
            "navigator.kind=llm",
            "executor.kind=ray",
            "navigator.url=[http://a:8000/v1, http://b:8001/v1]",
        ],
    )
    _check_endpoints(ray)  # pinned per actor: accepted
    assert ray.fingerprint() == load_config(None, ["navigator.kind=llm"]).fingerprint()
