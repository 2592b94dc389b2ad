"""himemvln.serve: the navigator server a robot streams RGB-D to, and its robot-side clients.

Server side (needs the ``[serve]`` extra: fastapi, uvicorn, python-multipart):

* :mod:`~himemvln.serve.app` — ``create_app(settings) -> FastAPI``;
* :mod:`~himemvln.serve.guard` — Host, token, content type and length before any body byte,
  then the body read with a cap and a timeout;
* :mod:`~himemvln.serve.server` — uvicorn with head/body timeouts and a connection cap;
* :mod:`~himemvln.serve.payload` and :mod:`~himemvln.serve.multipart` — a step body to a
  validated panorama (strict multipart);
* :mod:`~himemvln.serve.sessions` — one episode per session, its lock, expiry, JSONL log and
  transactional steps;
* :mod:`~himemvln.serve.agents` — one set of models per server, one light agent per episode;
* :mod:`~himemvln.serve.auth` — the bearer token (required off loopback).

Robot side (numpy, httpx, Pillow; never the server, never torch):

* :mod:`~himemvln.serve.client` — ``NavigatorClient`` with timeouts and retries;
* :mod:`~himemvln.serve.assembler` — 12 views from a single forward camera turning in place;
* :mod:`~himemvln.serve.ros2` — the ROS 2 bridge (rclpy import-guarded).

Shared: :mod:`~himemvln.serve.codec` (NPZ / PNG / JPEG encoding, decoding, validation) and
:mod:`~himemvln.serve.models` (the pydantic request and response models).

This package imports nothing at import time, so ``import himemvln.serve.client`` on a robot
pulls in neither FastAPI nor torch.
"""
