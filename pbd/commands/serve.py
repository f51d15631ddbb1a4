"""`pbd serve`: the crowd task on the web (workers fix actions in the browser; researchers
publish studies and watch them), a Starlette app served by uvicorn on the event log."""

from __future__ import annotations

import argparse

from pbd.commands._options import add_data_option
from pbd_model.errors import ValidationError

__all__ = ["register"]


def _port(text: str) -> int:
    try:
        port = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--port={text!r}: expected an integer 1..65535") from None
    if not 1 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"--port={port}: expected an integer 1..65535")
    return port


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    import uvicorn

    from pbd.web import create_app
    from pbd.web.security import ensure_admin_token
    from pipelines.paths import resolve_data_dir
    from pipelines.store.location import S3Location

    where = resolve_data_dir(args.data)
    if isinstance(where, S3Location):
        # several servers on several hosts may serve one study there: each folds what the others
        # append before answering (`pbd.web.app`); fail now, naming the URL, when the bucket
        # cannot be reached, listed or written (exit 2), not at a worker's first click
        from pipelines.store.objectlog import ObjectStore

        ObjectStore(where).probe_write()
        hash_at = str(where / "web" / "admin_token.sha256")
    else:
        data = Path(where)
        if data.exists() and not data.is_dir():
            raise ValidationError(f"--data={str(data)!r}: not a directory")
        hash_at = str(data / "web" / "admin_token.sha256")
    token = ensure_admin_token(where)
    if token is not None:
        print(
            f"admin token (shown once; its hash is in {hash_at}; delete that file to make a new "
            f"one):\n  {token}",
            flush=True,
        )
    print(f"folding the event log of {where} ...", flush=True)
    app = create_app(where, freeze_heap=True)
    print(f"researcher page: http://{args.host}:{args.port}/admin", flush=True)
    uvicorn.run(
        app,
        host=args.host,
        port=args.port,
        log_level=args.log_level,
        proxy_headers=args.proxy_headers,
        forwarded_allow_ips="127.0.0.1" if args.proxy_headers else None,
    )
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "serve",
        help="the crowd task on the web: workers fix poses in the browser, researchers publish studies",
        description="Example: pbd serve --data data --port 8000   (then open http://127.0.0.1:8000/admin)\n"
        "--data s3://bucket/prefix: several servers (hosts) may serve one study from one bucket.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_data_option(p)
    p.add_argument(
        "--host", default="127.0.0.1", help="address to bind (default 127.0.0.1: this machine only)"
    )
    p.add_argument("--port", type=_port, default=8000, help="port (default 8000)")
    p.add_argument("--log-level", default="info", choices=["critical", "error", "warning", "info", "debug"],
                   help="uvicorn's log level")
    p.add_argument(
        "--proxy-headers",
        action="store_true",
        help="trust X-Forwarded-Proto from a reverse proxy on 127.0.0.1 (for HTTPS cookies)",
    )
    p.set_defaults(func=run)
