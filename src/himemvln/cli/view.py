"""``himemvln view RUN_DIR``: the episode viewer, a static site (open its index.html)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any


def register(subparsers: Any) -> None:
    p: argparse.ArgumentParser = subparsers.add_parser(
        "view",
        help="write an episode viewer (static HTML) for an eval run",
        description="Write a self-contained static site for an eval run folder: the episode "
        "list (metrics, amnesia, how each episode ended; filter and sort) and, per episode, "
        "the top-down map and a step slider showing the 12 views with the candidates, their "
        "descriptions, novelty and priority, the Localer and Globaler texts, the prompt and "
        "raw answer, the parse status, the action and the memory graph at that step. Open "
        "OUT/index.html directly in a browser; no server is needed.",
    )
    p.add_argument("run_dir", type=Path, metavar="RUN_DIR", help="an eval --out folder")
    p.add_argument("--out", type=Path, help="site folder (default RUN_DIR/viewer)")
    p.add_argument(
        "--video", action="store_true", help="also one MP4 per episode (needs the 'video' extra)"
    )
    p.add_argument(
        "--serve", action="store_true", help="serve the site on http://127.0.0.1:PORT until Ctrl-C"
    )
    p.add_argument(
        "--port", type=int, default=8765, help="port for --serve (default 8765; 0 picks a free one)"
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from himemvln.eval.viewer.site import build_site

    site = build_site(args.run_dir, args.out, video=args.video)
    print(f"wrote {site.episodes} episodes to {site.index}")
    if site.videos:
        print(f"wrote {len(site.videos)} videos to {site.out_dir / 'videos'}")
    if args.serve:
        serve(site.out_dir, args.port)
    return 0


def serve(folder: Path, port: int) -> None:
    import functools
    import http.server

    handler = functools.partial(http.server.SimpleHTTPRequestHandler, directory=str(folder))
    with http.server.ThreadingHTTPServer(("127.0.0.1", port), handler) as server:
        bound = server.server_address[1]
        print(f"serving {folder} at http://127.0.0.1:{bound}/ (Ctrl-C stops)", flush=True)
        server.serve_forever()
